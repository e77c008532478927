// accuracy_table [SIZE] [THREADS] [FIRST_CASE]: issue 3's phantom table. For a SIZE³ phantom
// (default 256, ~200 grains at d50 = 20) it varies noise (SNR 10, 5, 3), grain size (12, 20, 40
// voxels across) and elongation, segments with the default options and prints a Markdown table:
// matched fraction at IoU >= 0.8, over-/under-segmentation, median volume error, run time.
//
// accuracy_table --tradeoff-csv FILE [--quick] [--threads N]: instead, the run-time-against-
// error sweep of bench/TRADEOFF.md on one phantom (256³, SNR 1.5, d50 = 12; --quick: 128³ and
// one timed repeat instead of three; times are process CPU seconds): knobs gaussian_sigma (0 = no
// denoise … 2), nlmeans_h_factor (h as a multiple of the estimated noise σ) and h_maxima (marker h,
// voxels); errors matched_fraction_miss (1 − matched at IoU ≥ 0.8), over_segmentation,
// under_segmentation.
//
// accuracy_table --stress [--quick] [--csv FILE] [--threads N] [--only NAME] [--seeds 3,4,5]
// (--only: the cases whose name contains NAME, e.g. "rings"; --seeds: instead of 3, 4, 5): the
// large (bench) version of issue 9's numerical stress cases of tests/imaging/stress_test.cc: 256³
// phantoms (~200 grains, d50 = 20; --quick: 128³, 70 grains, one seed instead of three) at SNR 2
// (Gaussian, non-local means, no denoising), with strong ring artefacts (amplitude 1.0, the
// phantom's maximum, at SNR 5 and at SNR 2) and rings 0.5. Each case must either meet its stated
// accuracy (matched fraction at IoU
// >= 0.8, over-/under-segmentation) or stop with a clear ct2dem error (--rings off on rings of
// strength >= 0.115 must stop: "refused"); every number of the result
// (grain table, summary) must be finite. Prints a Markdown table; exit 1 if a case breaks the
// contract. See RESULTS.md, "Numerical stress, bench size".
#include <fmt/format.h>
#include <omp.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "core/cli.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/labels_schema.h"
#include "imaging/evaluate.h"
#include "imaging/output.h"
#include "imaging/passes.h"
#include "imaging/phantom/phantom.h"
#include "imaging/rings.h"
#include "imaging/segment.h"

namespace {

struct Case {
  double snr, d50, elongation;
};

ct2dem::phantom::Phantom MakePhantom(int size, double snr, double d50, double elongation) {
  ct2dem::phantom::PhantomOptions po;
  po.size = size;
  po.snr = snr;
  po.d50 = d50;
  po.elongation = elongation;
  po.blur = 1;
  // ~200 grains at d50 = 20 in 256³; the count scales with (size / d50)³ at fixed fill.
  po.grains = std::max(8, static_cast<int>(std::lround(200.0 * std::pow(size / 256.0, 3) *
                                                       std::pow(20.0 / d50, 3))));
  po.seed = 11;
  // A floor, not a target: few large grains, or elongated ones, jam below the default 45 %.
  po.min_solid_fraction = 0.35;
  return ct2dem::phantom::GeneratePhantom(po);
}

ct2dem::imaging::InputVolume Input(const ct2dem::phantom::Phantom& ph) {
  ct2dem::imaging::InputVolume in;
  in.shape = ph.geometry.shape;
  in.dtype = ct2dem::imaging::Dtype::kUInt8;
  in.u8.assign(ph.grey.begin(), ph.grey.end());
  return in;
}

double CpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// bench/TRADEOFF.md rows for one phantom and three knobs.
int Tradeoff(const std::string& path, bool quick) {
  namespace im = ct2dem::imaging;
  const int size = quick ? 128 : 256;
  const int repeats = quick ? 1 : 3;
  // SNR 1.5 and small grains (d50 = 12): hard enough that the knobs matter (at SNR 3, d50 = 20
  // every setting but h = 0.5 is perfect).
  const double snr = 1.5, d50 = 12;
  const ct2dem::phantom::Phantom ph = MakePhantom(size, snr, d50, 0.8);
  const std::string case_name = fmt::format("phantom{}_snr{}_d{}", size, snr, d50);
  std::ofstream csv(path);
  if (!csv) throw ct2dem::IoError(fmt::format("accuracy_table: {}: cannot write", path));
  csv << "stage,case,knob,knob_value,error_name,error,error_unit,time_s,time_kind,threads,"
         "repeats\n";
  ct2dem::imaging::Grid grid;
  grid.shape = ph.geometry.shape;
  const double noise = im::EstimateNoiseSigma(std::span<const uint16_t>(ph.grey), grid);
  struct Config {
    std::string knob;
    double value;
    im::SegmentOptions options;
  };
  std::vector<Config> configs;
  for (double sigma : {0.0, 0.5, 0.75, 1.0, 1.5, 2.0}) {
    im::SegmentOptions o;
    o.denoise = sigma > 0 ? "gaussian" : "none";
    o.sigma = sigma;
    configs.push_back({"gaussian_sigma", sigma, o});
  }
  for (double f : {0.5, 1.0, 1.5, 2.0}) {
    im::SegmentOptions o;
    o.denoise = "nlmeans";
    o.nlm_h = f * noise;
    configs.push_back({"nlmeans_h_factor", f, o});
  }
  for (double h : {0.5, 1.0, 2.0, 3.0, 4.0}) {
    im::SegmentOptions o;
    o.h = h;
    configs.push_back({"h_maxima", h, o});
  }
  const int threads = omp_get_max_threads();
  for (Config& c : configs) {
    c.options.voxel_size = ph.geometry.voxel_size;
    std::vector<double> times;
    im::MatchStats m;
    bool failed = false;
    for (int r = 0; r < repeats; ++r) {
      // CPU time (user + system) of the process: the shared machine makes wall time noise.
      const double t0 = CpuSeconds();
      try {
        const im::SegmentResult res =
            im::Segment(Input(ph), c.options, ct2dem::ProgressMode::kNone);
        times.push_back(CpuSeconds() - t0);
        if (r == 0) m = im::MatchLabels(ph.labels, res.labels, 0.8);
      } catch (const ct2dem::Error& e) {
        // A refused configuration (a histogram that is not bimodal): every grain missed.
        std::cerr << fmt::format("{} = {}: {}\n", c.knob, c.value, e.what());
        times.push_back(CpuSeconds() - t0);
        failed = true;
        break;
      }
    }
    std::sort(times.begin(), times.end());
    const double t = times[times.size() / 2];
    const double errors[3] = {failed ? 1.0 : 1 - m.matched_fraction(),
                              failed ? 1.0 : m.over_fraction(), failed ? 1.0 : m.under_fraction()};
    const char* names[3] = {"matched_fraction_miss", "over_segmentation", "under_segmentation"};
    // A refused configuration has no segmentation to call over or under: its miss row only.
    for (int k = 0; k < (failed ? 1 : 3); ++k) {
      csv << fmt::format("imaging,{},{},{},{},{:.6g},1,{:.4g},cpu,{},{}\n", case_name, c.knob,
                         c.value, names[k], errors[k], t, threads, times.size());
    }
    std::cerr << fmt::format("{} = {}: miss {:.3f}, over {:.3f}, under {:.3f}, {:.2f} s\n", c.knob,
                             c.value, errors[0], errors[1], errors[2], t);
  }
  if (!csv) throw ct2dem::IoError(fmt::format("accuracy_table: {}: write failed", path));
  return 0;
}

// --stress: one case of the large stress bench.
struct StressCase {
  std::string name;
  double snr, rings;
  std::string denoise;
  std::string ring_mode;                    // --rings: off | on | auto
  double min_matched, max_over, max_under;  // stated accuracy
  bool may_refuse;                          // a clear ct2dem::Error is an accepted outcome
  std::string why;                          // where the stated bound comes from
};

// Every double the stage writes (grain table, summary): finite?
bool AllFinite(const ct2dem::imaging::SegmentResult& r) {
  for (const ct2dem::GrainRecord& g : r.grains) {
    for (double c : g.centroid) {
      if (!std::isfinite(c)) return false;
    }
    if (!std::isfinite(g.equivalent_diameter)) return false;
  }
  if (!std::isfinite(r.threshold) || !std::isfinite(r.separability) ||
      !std::isfinite(r.solid_fraction)) {
    return false;
  }
  const std::string summary = r.Summary().Dump();
  for (const char* bad : {"nan", "NaN", "inf", "Infinity"}) {
    if (summary.find(bad) != std::string::npos) return false;
  }
  return true;
}

// The result as the stage writes it (labels.h5: /labels and /grains), read back: every grain
// record finite, the geometry readable. The file is removed afterwards.
bool WrittenFileIsFinite(const ct2dem::imaging::SegmentResult& r) {
  const std::filesystem::path path =
      std::filesystem::temp_directory_path() / fmt::format("ct2dem-imaging-stress-{}.h5", getpid());
  {
    ct2dem::h5::File f = ct2dem::h5::File::Create(path);
    ct2dem::imaging::WriteLabels(f, r);
    f.Commit();
  }
  bool ok = true;
  {
    const ct2dem::h5::File f = ct2dem::h5::File::Open(path);
    const ct2dem::VolumeGeometry g = ct2dem::ReadVolumeGeometry(f);
    for (double v : g.voxel_size) ok = ok && std::isfinite(v) && v > 0;
    for (const ct2dem::GrainRecord& rec : ct2dem::ReadGrainTable(f)) {
      for (double c : rec.centroid) ok = ok && std::isfinite(c);
      ok = ok && std::isfinite(rec.equivalent_diameter);
    }
  }
  std::filesystem::remove(path);
  return ok;
}

int Stress(bool quick, const std::string& csv_path, const std::string& only,
           std::vector<uint64_t> seeds) {
  namespace im = ct2dem::imaging;
  const int size = quick ? 128 : 256;
  if (seeds.empty()) seeds = quick ? std::vector<uint64_t>{3} : std::vector<uint64_t>{3, 4, 5};
  // Bounds: SNR 2 and rings 1.0 at SNR 5 are the CI tests' bounds (tests/imaging/stress_test.cc,
  // where they are derived); rings 0.5 keeps issue 3's 95 % bar; rings 1.0 at SNR 2 combines the
  // two (the rings' grey offsets add to noise the Gaussian only partly removes): stated 80 %.
  // Without denoising at SNR 2 the threshold mislabels ~16 % of the voxels (Φ(−1) of a
  // one-sigma margin), so a clear refusal (histogram not bimodal) or the SNR 2 bar are accepted.
  // Each ring case runs with --rings off (the default) and with --rings auto. Bounds with the
  // correction: issue 3's 95 % bar at SNR 5 and the SNR 2 bar (90 %) at SNR 2, which corrected
  // cases must meet. With off: a strength at or above kRingResidualWarning must stop the stage
  // (NumericalError naming --rings auto and --allow-rings: "ok (refused)"); below it the old
  // bounds, and a case outside them passes only when the stage warned (strength >= 0.05) and it
  // is within the bound the warning states (kUncorrectedRing*: 85 % matched, 10 % cut, 5 %
  // merged).
  std::vector<StressCase> cases{
      {"snr2_gaussian", 2, 0, "gaussian", "auto", 0.90, 0.05, 0.05, false, "CI test bound"},
      {"snr2_nlmeans", 2, 0, "nlmeans", "auto", 0.90, 0.05, 0.05, false, "CI test bound"},
      {"snr2_no_denoise", 2, 0, "none", "auto", 0.90, 0.05, 0.05, true,
       "SNR 2 bound or a clear error"},
  };
  for (const char* mode : {"off", "auto"}) {
    const bool corr = std::string(mode) != "off";
    cases.push_back({"rings0.25_snr5", 5, 0.25, "gaussian", mode, 0.95, 0.05, 0.05, false,
                     "issue 3's 95 % bar"});
    cases.push_back(
        {"rings0.5_snr5", 5, 0.5, "gaussian", mode, 0.95, 0.05, 0.05, false, "issue 3's 95 % bar"});
    cases.push_back({"rings1.0_snr5", 5, 1.0, "gaussian", mode, corr ? 0.95 : 0.85, 0.05, 0.05,
                     false, corr ? "issue 3's 95 % bar" : "a clear refusal (strength >= 0.115)"});
    cases.push_back({"rings1.0_snr2", 2, 1.0, "gaussian", mode, corr ? 0.90 : 0.80, 0.05, 0.05,
                     false, corr ? "SNR 2 bar" : "a clear refusal (strength >= 0.115)"});
  }
  std::ofstream csv;
  if (!csv_path.empty()) {
    csv.open(csv_path);
    if (!csv) throw ct2dem::IoError(fmt::format("accuracy_table: {}: cannot write", csv_path));
    csv << "case,size,seed,snr,rings,denoise,ring_option,ring_strength,ring_corrected,outcome,"
           "truth_grains,found_grains,matched_fraction,over_fraction,under_fraction,"
           "median_volume_error,cpu_s,ring_correct_s,threads,bound_min_matched,verdict\n";
  }
  const int threads = omp_get_max_threads();
  int failures = 0, runs = 0;
  std::cout << fmt::format(
      "| case | --rings | size | seed | ring strength | outcome | grains true / found | matched "
      "@0.8 | over | under | median abs dV/V | CPU s | stated | verdict "
      "|\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const StressCase& c : cases) {
    if (!only.empty() && c.name.find(only) == std::string::npos) continue;
    for (uint64_t seed : seeds) {
      ct2dem::phantom::PhantomOptions po;
      po.size = size;
      po.grains = quick ? 70 : 200;
      po.snr = c.snr;
      po.ring_artifacts = c.rings;
      po.blur = 1;
      po.seed = seed;
      const ct2dem::phantom::Phantom ph = ct2dem::phantom::GeneratePhantom(po);
      im::SegmentOptions o;
      o.denoise = c.denoise;
      o.rings = c.ring_mode;
      o.voxel_size = ph.geometry.voxel_size;
      std::string outcome = "result";
      std::string verdict = "ok";
      im::MatchStats m;
      double strength = 0, correct_s = 0;
      bool corrected = false;
      const double t0 = CpuSeconds();
      try {
        const im::SegmentResult r = im::Segment(Input(ph), o, ct2dem::ProgressMode::kNone);
        m = im::MatchLabels(ph.labels, r.labels, 0.8);
        strength = r.ring_strength;
        corrected = r.rings_corrected;
        for (const im::PassTime& p : r.timings) {
          if (p.name == "ring_correct") correct_s += p.seconds;
        }
        if (!AllFinite(r) || !WrittenFileIsFinite(r)) {
          verdict = "FAIL: non-finite number in the result";
        } else if (m.matched_fraction() < c.min_matched || m.over_fraction() > c.max_over ||
                   m.under_fraction() > c.max_under) {
          // Outside the case's bound: --rings off with a measured strength in the warning band
          // (DecideRings in imaging/segment.cc warns there; from kRingResidualWarning it stops
          // instead, below) has its own stated bound, the one the warning prints
          // (kUncorrectedRing* in imaging/rings.h). Corrected rings must meet their bound
          // (session 7: the 31 px window and the edge windows).
          if (c.ring_mode == "off" && strength >= im::kRingStrengthThreshold &&
              m.matched_fraction() >= im::kUncorrectedRingMinMatched &&
              m.over_fraction() <= im::kUncorrectedRingMaxOver &&
              m.under_fraction() <= im::kUncorrectedRingMaxUnder) {
            outcome = "result + warning";
            verdict = "ok (warned bound)";
          } else {
            verdict = "FAIL: outside the stated accuracy";
          }
        }
      } catch (const ct2dem::Error& e) {
        const std::string msg = e.what();
        // --rings off on rings at or above kRingResidualWarning: the stage must stop with
        // NumericalError naming --rings auto and --allow-rings (issue 9's clear error).
        const size_t at = msg.find("ring strength ");
        const bool ring_refusal =
            c.ring_mode == "off" && dynamic_cast<const ct2dem::NumericalError*>(&e) != nullptr &&
            msg.find("--allow-rings") != std::string::npos &&
            msg.find("--rings auto") != std::string::npos && at != std::string::npos;
        if (ring_refusal) {
          strength = std::atof(msg.c_str() + at + 14);
          outcome = "refused (NumericalError: ring strength at or above the limit)";
          verdict = strength >= im::kRingResidualWarning ? "ok (refused)" : "FAIL: refused";
        } else {
          outcome = "stopped (" + msg.substr(0, std::min<size_t>(msg.size(), 90)) + ")";
          if (!c.may_refuse) verdict = "FAIL: refused";
        }
      }
      const double cpu = CpuSeconds() - t0;
      ++runs;
      if (verdict.rfind("ok", 0) != 0) ++failures;
      std::string shown = outcome;
      for (char& ch : shown) {
        if (ch == '|') ch = '/';
      }
      // The bound the verdict used: a warned uncorrected case is held to the warning's bound.
      const bool warned_bound = verdict == "ok (warned bound)";
      const std::string stated =
          warned_bound ? fmt::format(
                             "≥ {:.0f} %, ≤ {:.0f} % (the warning's bound for uncorrected rings "
                             "below {})",
                             100 * im::kUncorrectedRingMinMatched,
                             100 * im::kUncorrectedRingMaxOver, im::kRingResidualWarning)
                       : fmt::format("≥ {:.0f} %, ≤ {:.0f} % ({})", 100 * c.min_matched,
                                     100 * c.max_over, c.why);
      std::cout << fmt::format(
                       "| {} | {} | {}³ | {} | {:.3f}{} | {} | {} / {} | {:.1f} % | {:.1f} % | "
                       "{:.1f} % | {:.3f} | {:.1f} | {} | {} |",
                       c.name, c.ring_mode, size, seed, strength, corrected ? " (corrected)" : "",
                       shown, m.truth_grains, m.found_grains, 100 * m.matched_fraction(),
                       100 * m.over_fraction(), 100 * m.under_fraction(), m.median_volume_error,
                       cpu, stated, verdict)
                << std::endl;
      if (csv) {
        std::string quoted = outcome;
        for (char& ch : quoted) {
          if (ch == '"' || ch == ',') ch = ';';
        }
        csv << fmt::format(
            "{},{},{},{},{},{},{},{:.4g},{},\"{}\",{},{},{:.6g},{:.6g},{:.6g},{:.6g},{:.4g},{:.4g},"
            "{},"
            "{},{}\n",
            c.name, size, seed, c.snr, c.rings, c.denoise, c.ring_mode, strength, corrected ? 1 : 0,
            quoted, m.truth_grains, m.found_grains, m.matched_fraction(), m.over_fraction(),
            m.under_fraction(), m.median_volume_error, cpu, correct_s, threads,
            warned_bound ? im::kUncorrectedRingMinMatched : c.min_matched, verdict);
      }
    }
  }
  std::cout << fmt::format(
      "\n{} runs, {} breaking the contract; {} thread(s); CPU s of the process.\n", runs, failures,
      threads);
  if (csv && !csv) throw ct2dem::IoError(fmt::format("accuracy_table: {}: write failed", csv_path));
  return failures == 0 ? 0 : 1;
}

constexpr const char* kUsage =
    "usage:\n"
    "  imaging_accuracy_table [SIZE=256] [THREADS] [FIRST_CASE]   issue 3's phantom table\n"
    "  imaging_accuracy_table --tradeoff-csv FILE [--quick] [--threads N]\n"
    "      run time against error (bench/TRADEOFF.md CSV)\n"
    "  imaging_accuracy_table --stress [--quick] [--csv FILE] [--threads N] [--only NAME]\n"
    "                         [--seeds 3,4,5]\n"
    "      issue 9's numerical stress cases at 256^3 (--quick: 128^3); exit 1 if a case breaks\n"
    "      the contract (a result within its stated accuracy, or a clear error)\n"
    "See bench/imaging/RESULTS.md.\n";

int Table(int argc, char** argv) {
  // --tradeoff-csv FILE [--quick] [--threads N]
  std::string tradeoff, stress_csv, only;
  std::vector<uint64_t> seeds;
  bool quick = false, stress = false;
  std::vector<char*> positional{argv[0]};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return 0;
    }
    if (a == "--tradeoff-csv" && i + 1 < argc) {
      tradeoff = argv[++i];
    } else if (a == "--quick") {
      quick = true;
    } else if (a == "--stress") {
      stress = true;
    } else if (a == "--csv" && i + 1 < argc) {
      stress_csv = argv[++i];
    } else if (a == "--only" && i + 1 < argc) {
      only = argv[++i];
    } else if (a == "--seeds" && i + 1 < argc) {
      std::stringstream list(argv[++i]);
      std::string item;
      while (std::getline(list, item, ',')) seeds.push_back(std::stoull(item));
    } else if (a == "--threads" && i + 1 < argc) {
      omp_set_num_threads(std::stoi(argv[++i]));
    } else {
      positional.push_back(argv[i]);
    }
  }
  if (!tradeoff.empty()) return Tradeoff(tradeoff, quick);
  if (stress) return Stress(quick, stress_csv, only, seeds);
  argc = static_cast<int>(positional.size());
  argv = positional.data();
  const int size = argc > 1 ? std::stoi(argv[1]) : 256;
  if (argc > 2) omp_set_num_threads(std::stoi(argv[2]));
  const std::vector<Case> cases{{10, 20, 0.8}, {5, 20, 0.8}, {3, 20, 0.8}, {5, 12, 0.8},
                                {5, 40, 0.8},  {5, 20, 0.5}, {5, 20, 1.0}};
  std::cout << fmt::format(
      "| SNR | d50 (vox) | b/a | grains | found | matched @0.8 | over | under | median |ΔV|/V | "
      "segment (s) |\n|---|---|---|---|---|---|---|---|---|---|\n");
  const size_t first = argc > 3 ? std::stoul(argv[3]) : 0;
  for (size_t k = first; k < cases.size(); ++k) {
    const Case& c = cases[k];
    const ct2dem::phantom::Phantom ph = MakePhantom(size, c.snr, c.d50, c.elongation);
    ct2dem::imaging::InputVolume in = Input(ph);
    ct2dem::imaging::SegmentOptions o;
    o.voxel_size = ph.geometry.voxel_size;
    const auto t0 = std::chrono::steady_clock::now();
    const ct2dem::imaging::SegmentResult r =
        ct2dem::imaging::Segment(std::move(in), o, ct2dem::ProgressMode::kNone);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const ct2dem::imaging::MatchStats m = ct2dem::imaging::MatchLabels(ph.labels, r.labels, 0.8);
    std::cout
        << fmt::format(
               "| {} | {} | {} | {} | {} | {:.1f} % | {:.1f} % | {:.1f} % | {:.3f} | {:.2f} |",
               c.snr, c.d50, c.elongation, m.truth_grains, m.found_grains,
               100 * m.matched_fraction(), 100 * m.over_fraction(), 100 * m.under_fraction(),
               m.median_volume_error, seconds)
        << std::endl;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("accuracy_table", argc, argv, Table); }
