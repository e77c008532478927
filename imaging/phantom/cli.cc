#include "core/cli.h"

#include <fmt/format.h>

#include <chrono>

#include "core/error.h"
#include "core/log.h"
#include "imaging/phantom/phantom.h"

namespace ct2dem::phantom {

int RunPhantom(int argc, char** argv) {
  CLI::App app(
      "ct2dem-phantom: a synthetic µCT scan of densely packed sand grains with exact ground "
      "truth.\nWrites DIR/slices/slice_NNNN.tif (one TIFF per z) and DIR/truth.h5 (schema "
      "ct2dem/truth: true labels, grain table, exact SH surfaces, volumes, areas, centroids).\n"
      "Grain sizes: the packing scales the whole grading by one factor until it jams, so "
      "--grains and the container set the final size (reported); --grains 0 derives the count "
      "from --d50.");
  CommonOptions common;
  AddCommonOptions(app, common, "ct2dem-phantom");
  PhantomOptions o;
  std::string out;
  bool hdf5_grey = false;
  app.add_option("-o,--output", out, "Output directory (created if missing)")->required();
  app.add_option("--size", o.size, "Voxels along x and y (and z unless --size-z), 16..4096")
      ->capture_default_str();
  app.add_option("--size-z", o.size_z, "Voxels along z (0 = --size)")->capture_default_str();
  app.add_option("--grains", o.grains,
                 "Number of grains (0 = as many as grains of --d50 need to fill the container)")
      ->capture_default_str();
  app.add_option("--voxel-size", o.voxel_size, "Voxel edge length, metres")->capture_default_str();
  app.add_option("--container", o.container,
                 "cylinder (axis z, field of view = inscribed circle) or box")
      ->capture_default_str();
  app.add_option("--d50", o.d50,
                 "Median equivalent diameter of the grading, voxels (scaled by the packing "
                 "unless --grains 0)")
      ->capture_default_str();
  app.add_option("--size-spread", o.size_spread,
                 "Lognormal sigma of the equivalent diameter (0 = one size)")
      ->capture_default_str();
  app.add_option("--elongation", o.elongation, "Mean b/a of the base ellipsoid, 0.35..1 (1 = none)")
      ->capture_default_str();
  app.add_option("--flatness", o.flatness, "Mean c/b of the base ellipsoid, 0.35..1 (1 = none)")
      ->capture_default_str();
  app.add_option("--roughness", o.roughness,
                 "RMS relative amplitude of the random SH perturbation of the radius, 0..0.2")
      ->capture_default_str();
  app.add_option("--perturbation-degree", o.perturbation_degree,
                 "Largest SH degree of the perturbation, 0..10")
      ->capture_default_str();
  app.add_option("--truth-degree", o.truth_degree, "SH degree L of the exact truth surfaces, 8..40")
      ->capture_default_str();
  app.add_option("--min-solid-fraction", o.min_solid_fraction,
                 "Fail (exit 2) unless the packing reaches this solid fraction of the container, "
                 "0..0.6")
      ->capture_default_str();
  app.add_option("--supersampling", o.supersampling,
                 "Sub-samples per axis for partial-volume grey values of boundary voxels, 1..16")
      ->capture_default_str();
  app.add_option("--blur", o.blur, "Gaussian point-spread sigma, voxels (0 = none)")
      ->capture_default_str();
  app.add_option("--snr", o.snr,
                 "Contrast-to-noise ratio (solid grey - pore grey) / noise sigma (<= 0 = no noise)")
      ->capture_default_str();
  app.add_option("--bits", o.bits, "Bits per grey value of the slices: 8 or 16")
      ->capture_default_str();
  app.add_option("--ring-artifacts", o.ring_artifacts,
                 "Amplitude of concentric ring artefacts around the axis, relative to the contrast "
                 "(0 = none)")
      ->capture_default_str();
  app.add_option("--cupping", o.cupping,
                 "Beam-hardening cupping: relative drop of the solid grey at the axis (0 = none)")
      ->capture_default_str();
  app.add_flag("--hdf5-grey", hdf5_grey, "Also store the grey volume as /slices in truth.h5");
  ParseCommandLine(app, argc, argv, common);
  o.seed = common.seed;
  o.Validate();  // before anything is written

  const auto start = std::chrono::steady_clock::now();
  Progress progress(common.progress_mode());
  Phantom p = GeneratePhantom(o, &progress);
  WritePhantom(p, o, out, hdf5_grey, common);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  Json j = Json::MakeObject();
  j["output"] = out;
  j["grains"] = static_cast<int64_t>(p.grains.size());
  j["solid_fraction"] = p.solid_fraction;
  j["mean_neighbours"] = p.mean_neighbours;
  j["fraction_two_neighbours"] = p.fraction_two_neighbours;
  j["min_gap_voxels"] = p.min_gap;
  j["final_d50"] = p.final_d50;
  j["grains_shrunk"] = p.grains_shrunk;
  j["grains_rejected"] = p.grains_rejected;
  j["seconds"] = seconds;
  PrintSummary(common, j,
               fmt::format("{} grains placed in {}: solid fraction {:.3f}, {:.2f} neighbours per "
                           "grain within 1 voxel ({:.0f}% with at least 2), median diameter "
                           "{:.1f} voxels, {:.1f} s",
                           p.grains.size(), out, p.solid_fraction, p.mean_neighbours,
                           100 * p.fraction_two_neighbours, p.final_d50 / o.voxel_size, seconds));
  return 0;
}

}  // namespace ct2dem::phantom
