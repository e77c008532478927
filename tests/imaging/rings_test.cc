// Ring-artefact detection and correction (imaging/rings.h): a synthetic slice with a known ring
// profile, the 128³ phantom with the phantom's rings corrected against uncorrected (matched
// grains and grey error against the same phantom rendered without rings), a ring-free volume
// changed by less than a stated amount, the detector and its warning, and the options.
//
// Cost: generating one 128³ phantom (~4-5 CPU s, its packing) is most of a test, and ctest runs
// every test in its own process, so each phantom is made in one test only: the SNR 5 test also
// checks the warning of --rings off (on its own --rings off run), the SNR 2 test also checks the
// ring-free volume (its ring-free rendering is that volume), and the slice-range test uses a
// synthetic stack of ringed slices. 4 phantoms and 10 segmentations in all (7 and 12 before).
#include "imaging/rings.h"

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <numbers>

#include "core/error.h"
#include "imaging/evaluate.h"
#include "imaging/internal/steps.h"
#include "imaging/phantom/phantom.h"
#include "imaging/segment.h"

namespace ct2dem::imaging {
namespace {

phantom::Phantom Phantom128(double snr, double rings) {
  phantom::PhantomOptions po;
  po.size = 128;
  po.grains = 70;
  po.snr = snr;
  po.blur = 1;
  po.seed = 3;
  po.ring_artifacts = rings;
  return phantom::GeneratePhantom(po);
}

InputVolume Input(const phantom::Phantom& ph) {
  InputVolume in;
  in.shape = ph.geometry.shape;
  in.dtype = Dtype::kUInt8;
  in.u8.assign(ph.grey.begin(), ph.grey.end());
  return in;
}

struct Outcome {
  SegmentResult result;
  std::vector<float> gray;  // the filtered (and corrected) grey volume
  MatchStats match;
};

// Segments the phantom with --rings `rings`. With `log`, the stage's stderr is captured into it
// (and echoed).
Outcome SegmentPhantom(const phantom::Phantom& ph, const std::string& rings,
                       std::string* log = nullptr, bool allow_rings = false) {
  SegmentOptions o;
  o.voxel_size = ph.geometry.voxel_size;
  o.rings = rings;
  o.allow_rings = allow_rings;
  Outcome run;
  if (log) ::testing::internal::CaptureStderr();
  run.result = Segment(Input(ph), o, ProgressMode::kNone,
                       [&](const std::vector<float>& g, float, bool) { run.gray = g; });
  if (log) {
    *log = ::testing::internal::GetCapturedStderr();
    std::cerr << *log;
  }
  run.match = MatchLabels(ph.labels, run.result.labels, 0.8);
  std::cerr << "  --rings " << rings << ": strength " << run.result.ring_strength
            << (run.result.rings_corrected ? " (corrected)" : "") << ", "
            << 100 * run.match.matched_fraction() << " % matched, over " << run.match.over
            << ", under " << run.match.under << ", median |dV|/V " << run.match.median_volume_error
            << "\n";
  return run;
}

// RMS of a − b over the voxels within `r` of the slice centre (the phantom's field of view
// has radius n/2 − 1.4; the outside is the noise-free fill value).
double RmsInside(const std::vector<float>& a, const std::vector<float>& b, uint64_t n,
                 double r = 62) {
  double s = 0;
  uint64_t count = 0;
  const double c = 0.5 * (static_cast<double>(n) - 1);
  for (uint64_t i = 0; i < a.size(); ++i) {
    const double x = static_cast<double>(i % n) - c, y = static_cast<double>((i / n) % n) - c;
    if (x * x + y * y > r * r) continue;
    const double d = static_cast<double>(a[i]) - b[i];
    s += d * d;
    ++count;
  }
  return std::sqrt(s / static_cast<double>(count));
}

// An n × n slice of 40 discs (grains, contrast 100, radii 8-15 px, centres in [10, n − 10))
// over a background with a smooth radial trend, as cupping, plus a ring profile: ±30 grey levels
// on 20 % of the radii (1-pixel rings, linear in between) about `centre`; `seed` draws both.
struct RingedSlice {
  std::vector<float> clean, ringed;
};
RingedSlice MakeRingedSlice(uint64_t n, std::array<double, 2> centre, uint64_t seed) {
  RingedSlice out{std::vector<float>(n * n), std::vector<float>(n * n)};
  std::vector<double> ring(3 * n / 2, 0.0);  // radii up to √2 n + 1 (300 at n = 200)
  uint64_t state = seed;
  auto uniform = [&] {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(state >> 11) / 9007199254740992.0;
  };
  for (double& a : ring) a = uniform() < 0.2 ? (uniform() < 0.5 ? -30.0 : 30.0) : 0.0;
  const double span = static_cast<double>(n) - 20;
  std::vector<std::array<double, 3>> discs;
  for (int k = 0; k < 40; ++k)
    discs.push_back({10 + span * uniform(), 10 + span * uniform(), 8 + 7 * uniform()});
  for (uint64_t y = 0; y < n; ++y) {
    for (uint64_t x = 0; x < n; ++x) {
      const double rho = std::hypot(x - centre[0], y - centre[1]);
      double v = 60 + 20 * rho / 140;
      for (const auto& d : discs) {
        if (std::hypot(x - d[0], y - d[1]) <= d[2]) {
          v += 100;
          break;
        }
      }
      const auto k = static_cast<size_t>(rho);
      const double t = rho - static_cast<double>(k);
      out.clean[y * n + x] = static_cast<float>(v);
      out.ringed[y * n + x] = static_cast<float>(v + (1 - t) * ring[k] + t * ring[k + 1]);
    }
  }
  return out;
}

// A 200 × 200 slice of MakeRingedSlice about a centre off the slice centre. Stated: the
// correction removes at least half of the ring image's RMS outside the 2-pixel centre it leaves
// alone (measured: 10.6 → 4.3 grey levels). The radial median (15 px) keeps discs of 16–30 px
// and the trend, the angular median keeps little of the structure; what is left is the rings'
// slow part (the median of a window holding ~3 ring radii of one sign moves with them), the
// structure's leak where few discs cross a radius, and the slice's corners, where only some
// angles have a complete window.
TEST(Rings, CorrectionRemovesAKnownRingProfileFromASlice) {
  const uint64_t n = 200;
  const std::array<double, 2> centre{97.3, 103.6};
  const RingedSlice slice = MakeRingedSlice(n, centre, 7);
  const std::vector<float>& clean = slice.clean;
  const std::vector<float>& ringed = slice.ringed;
  const RingEstimator e(n, n, centre, {});
  std::vector<float> corrected = ringed;
  e.Subtract(corrected.data(), e.Profile(corrected.data()));
  double before = 0, after = 0;
  for (uint64_t i = 0; i < n * n; ++i) {
    const double rho =
        std::hypot(static_cast<double>(i % n) - centre[0], static_cast<double>(i / n) - centre[1]);
    if (rho < 3) continue;
    before += std::pow(ringed[i] - clean[i], 2);
    after += std::pow(corrected[i] - clean[i], 2);
  }
  before = std::sqrt(before / (n * n));
  after = std::sqrt(after / (n * n));
  std::cerr << "RMS ring error " << before << " -> " << after << " grey levels\n";
  EXPECT_LT(after, 0.5 * before);
}

// The phantom's strongest rings (amplitude 1.0: N(0, 1) × contrast on 20 % of the radii) at
// SNR 5 and SNR 2, corrected (--rings on, and the default auto, which must detect them) against
// uncorrected (--rings off --allow-rings). Stated: with the correction, the accuracy bars of the
// ring-free stress cases (≥ 95 % matched at SNR 5 as issue 3 asks, ≥ 90 % at SNR 2 as
// Stress.Snr2MeetsTheStatedAccuracyWithGaussianAndNonLocalMeans), over/under ≤ 5 % (measured
// 100 % and 100 % with the 31 px window strong rings get, session 7; 97.1 % and 92.9 % with
// 15 px; 88.6 % and 84.3 % uncorrected). The RMS grey error to the same phantom rendered without
// rings (same noise: the rings have their own random stream), after the same Gaussian: inside
// radius 54 and over the whole field of view at most 0.75 of the uncorrected error (measured
// 0.66 / 0.61 at SNR 5, 0.70 / 0.65 at SNR 2). The bound was 0.6 inside with the 15 px window:
// the 31 px median removes pores narrower than ~16 px, so this small cylinder's radially layered
// packing (R/d50 ≈ 2.3) leaks ±0.04–0.08 × contrast into the profile at some radii. It trades
// grey error for grains (the rings that cut grains are removed) and the grains are what the
// stage delivers; the outer band, corrected now (edge windows), made the whole-field ratio
// better (was ≤ 0.9). Returns the runs (`clean` is the ring-free rendering, `reference` its
// --rings off run) for the checks each SNR's test adds.
struct PhantomRuns {
  phantom::Phantom clean;
  Outcome reference, off, on, automatic;
  std::string off_log;  // the stage's stderr during `off` (with --allow-rings)
  std::string refusal;  // the message of --rings off without --allow-rings (SNR 5 only)
};
PhantomRuns ExpectPhantomRingsCorrected(double snr) {
  SCOPED_TRACE(fmt::format("SNR {}", snr));
  std::cerr << "SNR " << snr << "\n";
  PhantomRuns r;
  {
    const phantom::Phantom ringed = Phantom128(snr, 1.0);
    // --rings off stops on rings this strong (checked at SNR 5); --allow-rings keeps them.
    r.off = SegmentPhantom(ringed, "off", &r.off_log, true);
    if (snr >= 5) {
      SegmentOptions o;
      o.voxel_size = ringed.geometry.voxel_size;
      try {
        Segment(Input(ringed), o, ProgressMode::kNone);
        ADD_FAILURE() << "--rings off (the default) must stop on rings of strength "
                      << r.off.result.ring_strength;
      } catch (const NumericalError& e) {
        r.refusal = e.what();
      }
    }
    r.on = SegmentPhantom(ringed, "on");
    r.automatic = SegmentPhantom(ringed, "auto");
  }
  r.clean = Phantom128(snr, 0.0);
  r.reference = SegmentPhantom(r.clean, "off");
  EXPECT_FALSE(r.off.result.rings_corrected);
  EXPECT_GE(r.off.result.ring_strength, kRingStrengthThreshold);
  EXPECT_TRUE(r.automatic.result.rings_corrected);
  EXPECT_EQ(r.automatic.result.labels, r.on.result.labels);
  const double bar = snr >= 5 ? 0.95 : 0.90;
  EXPECT_GE(r.on.match.matched_fraction(), bar);
  EXPECT_LE(r.on.match.over_fraction(), 0.05);
  EXPECT_LE(r.on.match.under_fraction(), 0.05);
  EXPECT_GT(r.on.match.matched_fraction(), r.off.match.matched_fraction());
  const double e_off = RmsInside(r.off.gray, r.reference.gray, 128);
  const double e_on = RmsInside(r.on.gray, r.reference.gray, 128);
  const double i_off = RmsInside(r.off.gray, r.reference.gray, 128, 54);
  const double i_on = RmsInside(r.on.gray, r.reference.gray, 128, 54);
  std::cerr << "  RMS grey error to the ring-free rendering: whole field of view off " << e_off
            << ", on " << e_on << " (ratio " << e_on / e_off << "); radius <= 54 off " << i_off
            << ", on " << i_on << " (ratio " << i_on / i_off << ")\n";
  EXPECT_LT(i_on, 0.75 * i_off);
  EXPECT_LT(e_on, 0.75 * e_off);
  return r;
}

// SNR 5, and --rings off on these strong rings (strength ≥ kRingResidualWarning) stops with
// NumericalError naming the stage, the measured value, the limit and the ways out (--rings
// auto, --ring-centre, --allow-rings); with --allow-rings it warns instead and records that the
// rings were kept.
TEST(Rings, PhantomRingsCorrectedAtSnr5AndUncorrectedStopUnlessAllowed) {
  const PhantomRuns r = ExpectPhantomRingsCorrected(5);
  const std::string strength = fmt::format("{:.3f}", r.off.result.ring_strength);
  EXPECT_GE(r.off.result.ring_strength, kRingResidualWarning);
  for (const std::string& needle :
       {std::string("imaging: ring artefacts: ring strength"), strength,
        fmt::format("{}", kRingResidualWarning), std::string("--rings auto"),
        std::string("--ring-centre"), std::string("--allow-rings")}) {
    EXPECT_NE(r.refusal.find(needle), std::string::npos) << needle << " in: " << r.refusal;
  }
  const std::string& log = r.off_log;
  EXPECT_NE(log.find("imaging: ring artefacts: ring strength"), std::string::npos) << log;
  EXPECT_NE(log.find("--allow-rings"), std::string::npos) << log;
  EXPECT_NE(log.find(strength), std::string::npos) << log;
  EXPECT_TRUE(r.off.result.rings_allowed);
  EXPECT_FALSE(r.automatic.result.rings_allowed);
  const std::string summary = r.off.result.Summary().Dump();
  EXPECT_NE(summary.find("\"ring_strength\""), std::string::npos) << summary;
  EXPECT_NE(summary.find("\"rings_allowed\":true"), std::string::npos) << summary;
}

// SNR 2, and its ring-free rendering: the detector stays below the threshold (so the default
// auto leaves it bit-identical to --rings off), and forcing the correction changes it little.
// Stated: RMS grey change ≤ 2 % of the contrast (the correction subtracts the angular median of
// the structure residual, measured ~0.8 %), labels matched to the uncorrected ones at IoU ≥ 0.95
// for ≥ 97 % of the grains, and the same matched fraction against the truth within 2 points.
// SNR 2 is the noisier of the two (the higher ring-free strength floor, 0.025 against 0.017).
TEST(Rings, PhantomRingsCorrectedAtSnr2AndRingFreeVolumeLeftAloneByAutoChangedLittleByOn) {
  const PhantomRuns r = ExpectPhantomRingsCorrected(2);
  const phantom::Phantom& ph = r.clean;
  const Outcome& off = r.reference;
  std::cerr << "ring-free volume\n";
  const Outcome automatic = SegmentPhantom(ph, "auto");
  const Outcome on = SegmentPhantom(ph, "on");
  EXPECT_LT(off.result.ring_strength, kRingStrengthThreshold);
  EXPECT_FALSE(automatic.result.rings_corrected);
  EXPECT_EQ(automatic.result.labels, off.result.labels);
  EXPECT_EQ(automatic.gray, off.gray);
  const double contrast = static_cast<double>(ph.solid_grey) - ph.pore_grey;
  const double change = RmsInside(on.gray, off.gray, 128);
  std::cerr << "  --rings on changes the ring-free grey by " << change << " grey levels RMS ("
            << 100 * change / contrast << " % of the contrast)\n";
  EXPECT_LE(change, 0.02 * contrast);
  const MatchStats same = MatchLabels(off.result.labels, on.result.labels, 0.95);
  EXPECT_GE(same.matched_fraction(), 0.97);
  EXPECT_NEAR(on.match.matched_fraction(), off.match.matched_fraction(), 0.02);
}

// Slices are corrected independently: correcting slices [z0, z1) of a volume gives those
// slices exactly what correcting the whole volume gives (slab processing relies on it) and
// leaves the others untouched, and the result does not depend on the thread count (1 against
// 2). On a 64-slice stack of 128 × 128 synthetic ringed slices (MakeRingedSlice, a different
// seed per slice, so that a slice corrected with another slice's data would differ): the
// property is about which slices are read and written, which the phantom (~5 CPU s to make)
// does not test better.
TEST(Rings, SliceRangesAndThreadCountsGiveTheSameCorrection) {
  const uint64_t n = 128, nz = 64, z0 = 20, z1 = 45;
  const std::array<double, 2> centre{63.5, 63.5};
  Grid g;
  g.shape = {nz, n, n};
  const uint64_t plane = n * n;
  std::vector<float> volume(g.size());
  for (uint64_t z = 0; z < nz; ++z) {
    const RingedSlice s = MakeRingedSlice(n, centre, 11 + z);
    std::copy(s.ringed.begin(), s.ringed.end(), volume.begin() + static_cast<int64_t>(z * plane));
  }
  const RingEstimator e(n, n, centre, {});
  std::vector<float> whole = volume, part = volume, serial = volume;
  const int saved = omp_get_max_threads();
  omp_set_num_threads(2);
  CorrectRings(whole, g, 0, g.nz(), e);
  CorrectRings(part, g, z0, z1, e);
  omp_set_num_threads(1);
  CorrectRings(serial, g, 0, g.nz(), e);
  omp_set_num_threads(saved);
  EXPECT_NE(whole, volume);  // the rings were there to correct
  const auto at = [&](uint64_t z) { return static_cast<int64_t>(z * plane); };
  EXPECT_TRUE(std::equal(part.begin() + at(z0), part.begin() + at(z1), whole.begin() + at(z0)));
  EXPECT_TRUE(std::equal(part.begin(), part.begin() + at(z0), volume.begin()));
  EXPECT_TRUE(std::equal(part.begin() + at(z1), part.end(), volume.begin() + at(z1)));
  EXPECT_EQ(serial, whole);
}

TEST(Rings, CentreOptionAndValidation) {
  FieldOfView fov;
  EXPECT_EQ(RingCentre("slice", 100, 80, {0, 0, 0}, fov), (std::array<double, 2>{49.5, 39.5}));
  EXPECT_EQ(RingCentre("fov", 100, 80, {0, 0, 0}, fov), (std::array<double, 2>{49.5, 39.5}));
  fov = {40.25, 41.5, 30};
  EXPECT_EQ(RingCentre("fov", 100, 80, {0, 0, 0}, fov), (std::array<double, 2>{40.25, 41.5}));
  // Pixels of the original slices, shifted by the crop (x, y, z offset).
  EXPECT_EQ(RingCentre("512.5,500", 100, 80, {400, 450, 7}, fov),
            (std::array<double, 2>{112.5, 50}));
  for (const char* bad : {"centre", "1,2,3", "1,", "nan,2", ""}) {
    try {
      ValidateRingCentre(bad);
      FAIL() << bad;
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find("--ring-centre"), std::string::npos) << e.what();
    }
  }
  SegmentOptions o;
  o.rings = "yes";
  EXPECT_THROW(o.Validate(), InvalidArgument);
  o.rings = "on";
  o.ring_window = 2;
  EXPECT_THROW(o.Validate(), InvalidArgument);
  o.ring_window = 15;
  EXPECT_NO_THROW(o.Validate());
}

// The decision alone, for each band of the measured strength (no phantom: a RingMeasure as
// MeasureRings returns it): below kRingStrengthThreshold nothing is said or done; in the
// warning band --rings off runs uncorrected and the warning states the accuracy stated for
// that case (kUncorrectedRing*, the bounds bench/imaging/accuracy_table.cc holds such runs to);
// from kRingResidualWarning --rings off stops unless --allow-rings, whose warning says that no
// accuracy is stated; auto corrects from the threshold, with the wider window from the limit.
TEST(Rings, DecisionAndMessagesForEachStrengthBand) {
  auto decide = [](double strength, const std::string& mode, bool allow, std::string* log) {
    SegmentOptions o;
    o.rings = mode;
    o.allow_rings = allow;
    SegmentResult result;
    const RingMeasure m{.rms = 100 * strength, .contrast = 100, .strength = strength};
    ::testing::internal::CaptureStderr();
    bool corrected = false;
    try {
      corrected = internal::DecideRings(m, o, result);
    } catch (...) {
      *log = ::testing::internal::GetCapturedStderr();
      throw;
    }
    *log = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(corrected, result.rings_corrected);
    return result;
  };
  std::string log;
  SegmentResult r = decide(0.02, "off", false, &log);
  EXPECT_FALSE(r.rings_corrected);
  EXPECT_EQ(log.find("ring artefacts"), std::string::npos) << log;

  r = decide(0.09, "off", false, &log);
  EXPECT_FALSE(r.rings_corrected);
  EXPECT_FALSE(r.rings_allowed);
  for (const std::string& needle :
       {std::string("ring strength 0.090"), std::string("--rings auto"),
        fmt::format(">= {:.0f} % of the grains matched", 100 * kUncorrectedRingMinMatched),
        fmt::format("<= {:.0f} % cut", 100 * kUncorrectedRingMaxOver),
        fmt::format("<= {:.0f} % merged", 100 * kUncorrectedRingMaxUnder)}) {
    EXPECT_NE(log.find(needle), std::string::npos) << needle << " in: " << log;
  }
  r = decide(0.09, "auto", false, &log);
  EXPECT_TRUE(r.rings_corrected);
  EXPECT_EQ(r.ring_window, kDefaultRingWindow);

  EXPECT_THROW(decide(0.12, "off", false, &log), NumericalError);
  r = decide(0.12, "off", true, &log);
  EXPECT_FALSE(r.rings_corrected);
  EXPECT_TRUE(r.rings_allowed);
  EXPECT_NE(log.find("no accuracy is stated"), std::string::npos) << log;
  r = decide(0.12, "auto", false, &log);
  EXPECT_TRUE(r.rings_corrected);
  EXPECT_EQ(r.ring_window, kStrongRingWindow);
  EXPECT_NE(log.find("may still cut grains"), std::string::npos) << log;
}

}  // namespace
}  // namespace ct2dem::imaging
