#include "imaging/cli.h"

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <sstream>

#include "core/cli.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/log.h"
#include "core/progress.h"
#include "core/provenance.h"
#include "imaging/output.h"
#include "imaging/reader.h"
#include "imaging/segment.h"
#include "imaging/slab.h"

namespace ct2dem {
namespace fs = std::filesystem;
using imaging::SegmentOptions;

namespace {

std::array<uint64_t, 3> ParseShape(const std::string& text) {
  std::array<uint64_t, 3> shape{0, 0, 0};
  if (text.empty()) return shape;
  std::stringstream ss(text);
  std::string item;
  int k = 0;
  while (std::getline(ss, item, ',')) {
    if (k >= 3) break;
    try {
      size_t used = 0;
      const long long v = std::stoll(item, &used);
      if (used != item.size() || v <= 0) throw std::invalid_argument(item);
      shape[k] = static_cast<uint64_t>(v);
    } catch (const std::exception&) {
      throw InvalidArgument(
          fmt::format("imaging: --shape '{}': '{}' is not a positive integer", text, item));
    }
    ++k;
  }
  if (k != 3 || std::getline(ss, item, ',')) {
    throw InvalidArgument(fmt::format("imaging: --shape '{}': expected z,y,x", text));
  }
  return shape;
}

// "8G", "512M", "2000000000" → bytes.
uint64_t ParseBytes(const std::string& text) {
  if (text.empty()) return 0;
  size_t used = 0;
  double v = 0;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  double scale = 1;
  const std::string unit = text.substr(used);
  if (unit == "" || unit == "B") {
    scale = 1;
  } else if (unit == "K" || unit == "KB") {
    scale = 1024.0;
  } else if (unit == "M" || unit == "MB") {
    scale = 1024.0 * 1024;
  } else if (unit == "G" || unit == "GB") {
    scale = 1024.0 * 1024 * 1024;
  } else {
    used = 0;
  }
  if (used == 0 || !(v > 0)) {
    throw InvalidArgument(fmt::format(
        "imaging: --memory-limit '{}': expected a positive size such as 8G or 512M", text));
  }
  return static_cast<uint64_t>(v * scale);
}

}  // namespace

int RunImaging(int argc, char** argv) {
  CLI::App app(
      "Segment a µCT stack into grains: denoise, threshold, fill holes, exact 3-D distance map, "
      "h-maxima marker watershed. Writes labels.h5 and a labels.xdmf sidecar for ParaView.");
  CommonOptions common;
  AddCommonOptions(app, common, "ct2dem-imaging");
  imaging::ReadOptions read;
  SegmentOptions seg;
  std::string output, shape_text, roi_text, memory_text;
  std::vector<double> voxel_size;
  double threshold = std::nan("");
  bool no_fill = false, keep_gray = false;
  app.add_option("input", read.input,
                 "Slice directory (TIFF/PNG), multipage TIFF, raw file (with --shape), or "
                 "file.h5:/dataset")
      ->required();
  app.add_option("-o,--output", output, "Output labels.h5")->required();
  app.add_option("--voxel-size", voxel_size, "Voxel size in metres: one value or x,y,z")
      ->delimiter(',')
      ->expected(1, 3);
  app.add_option("--roi", roi_text, "Crop x,y,z,nx,ny,nz (voxels) before anything else");
  app.add_option("--shape", shape_text, "Raw input: z,y,x");
  app.add_option("--dtype", read.dtype, "Raw input: uint8, uint16 or float32")
      ->capture_default_str();
  app.add_option("--endian", read.endian, "Raw input: little or big")->capture_default_str();
  app.add_option("--denoise", seg.denoise,
                 "gaussian, median (3x3x3), nlmeans (non-local means per slice) or none")
      ->capture_default_str();
  app.add_option("--nlm-h", seg.nlm_h,
                 "nlmeans strength h in grey levels of the input (0 = the estimated noise sigma)")
      ->capture_default_str();
  app.add_option("--sigma", seg.sigma, "Gaussian sigma (voxels)")->capture_default_str();
  app.add_option("--rings", seg.rings,
                 "Ring-artefact correction after denoising (polar median, Sijbers & Postnov "
                 "2004): off (warns when the measured ring strength is >= 0.05 of the "
                 "grain/pore contrast, stops from 0.115 unless --allow-rings), on, or auto "
                 "(corrects from 0.05)")
      ->capture_default_str();
  app.add_flag("--allow-rings", seg.allow_rings,
               "With --rings off: keep rings of strength >= 0.115 (which cut grains) uncorrected "
               "with a warning instead of stopping");
  app.add_option("--ring-centre", seg.ring_centre,
                 "Rotation centre of the rings: slice (centre of the slices as read), fov "
                 "(centre of the field of view) or cx,cy in pixels of the original slices")
      ->capture_default_str();
  app.add_option("--ring-window", seg.ring_window,
                 "Radial median length of the ring correction (pixels): longer than the rings are "
                 "wide, shorter than the smooth trends (cupping) it must keep; 0 = 15, or 31 for "
                 "a ring strength >= 0.115")
      ->capture_default_str();
  app.add_option("--threshold", threshold, "Grey threshold (default: Otsu on the 3-D histogram)");
  app.add_option("--solid", seg.solid, "Which phase is solid: bright or dark")
      ->capture_default_str();
  app.add_flag("--no-fill-holes", no_fill, "Do not fill pores enclosed in the solid");
  app.add_option("--min-speck", seg.min_speck, "Remove solid specks under this many voxels")
      ->capture_default_str();
  app.add_option("--fov", seg.fov,
                 "Field of view: auto, none, or cx,cy,r in pixels of the original slices")
      ->capture_default_str();
  app.add_option("--h", seg.h, "h of the h-maxima markers of the distance map (voxels)")
      ->capture_default_str();
  app.add_option("--connectivity", seg.connectivity, "6 or 26")->capture_default_str();
  app.add_option("--watershed", seg.watershed,
                 "ascent (raster-order steepest ascent + pass merging, fast) or flood (priority "
                 "flooding); same h-maxima criterion")
      ->capture_default_str();
  app.add_option("--merge-ratio", seg.merge_ratio,
                 "Merge neighbours whose contact area exceeds this fraction of the smaller "
                 "grain's surface (0 = off)")
      ->capture_default_str();
  app.add_option("--min-voxels", seg.min_voxels, "Drop grains under this many voxels")
      ->capture_default_str();
  app.add_flag("--keep-gray", keep_gray, "Also write the filtered grey volume as /gray");
  uint64_t halo = 48, slab_slices = 0;
  app.add_option("--memory-limit", memory_text,
                 "Working memory (e.g. 8G); a volume needing more (input + 8 bytes per voxel) is "
                 "processed in overlapping z-slabs");
  app.add_option("--halo", halo,
                 "Slab processing: slices read on each side of a slab's core; must exceed the "
                 "longest grain (checked)")
      ->capture_default_str();
  app.add_option("--slab-slices", slab_slices,
                 "Process in slabs of this many core slices whatever the memory (0 = from "
                 "--memory-limit)")
      ->capture_default_str();
  ParseCommandLine(app, argc, argv, common);

  if (!voxel_size.empty()) {
    if (voxel_size.size() == 2) {
      throw InvalidArgument("imaging: --voxel-size: give one value or three (x,y,z)");
    }
    seg.voxel_size = voxel_size.size() == 1
                         ? std::array<double, 3>{voxel_size[0], voxel_size[0], voxel_size[0]}
                         : std::array<double, 3>{voxel_size[0], voxel_size[1], voxel_size[2]};
  } else {
    LogWarning("no --voxel-size: lengths are in voxels (voxel size 1 m)");
  }
  if (!std::isnan(threshold)) seg.threshold = threshold;
  seg.fill_holes = !no_fill;
  seg.Validate();
  read.shape = ParseShape(shape_text);
  if (!roi_text.empty()) read.roi = imaging::Roi::Parse(roi_text);
  const uint64_t memory_limit = ParseBytes(memory_text);
  const fs::path out_path = output;
  if (!out_path.parent_path().empty() && !fs::is_directory(out_path.parent_path())) {
    throw InvalidArgument(fmt::format("imaging: -o {}: directory {} does not exist", output,
                                      out_path.parent_path().string()));
  }

  // Slab processing when the in-memory pipeline would exceed --memory-limit (or when asked).
  imaging::SlabOptions slab_options;
  slab_options.memory_limit = memory_limit;
  slab_options.halo = halo;
  slab_options.core_slices = slab_slices;
  // The limit bounds the peak RSS: what the process holds already does not count as working
  // memory.
  slab_options.baseline = imaging::ProcessResidentBytes();
  bool use_slabs = slab_slices > 0;
  if (memory_limit > 0 && !use_slabs) {
    imaging::ReadOptions probe_options = read;
    probe_options.probe = true;
    const imaging::InputVolume probe = imaging::ReadVolume(probe_options);
    const uint64_t elem = probe.dtype == imaging::Dtype::kUInt8    ? 1
                          : probe.dtype == imaging::Dtype::kUInt16 ? 2
                                                                   : 4;
    const uint64_t need = imaging::InMemoryBytes(probe.shape, elem);
    if (need + slab_options.baseline > memory_limit) {
      LogInfo("the volume needs about {:.2f} GB in memory, above --memory-limit {}: slabs",
              static_cast<double>(need) / (1 << 30), memory_text);
      use_slabs = true;
    }
  }

  h5::File file = h5::File::Create(out_path);
  std::vector<InputRef> inputs;
  imaging::SegmentResult result;
  if (use_slabs) {
    std::vector<fs::path> files;
    result = imaging::SegmentInSlabs(read, seg, slab_options, file, keep_gray,
                                     common.progress_mode(), &files);
    for (const fs::path& f : files) inputs.push_back(DescribeInput(f));
  } else {
    imaging::InputVolume input;
    {
      Progress read_progress(common.progress_mode());
      input = imaging::ReadVolume(read, &read_progress);
    }
    LogInfo("read {} x {} x {} voxels (z, y, x) of {} from {}", input.shape[0], input.shape[1],
            input.shape[2], imaging::DtypeName(input.dtype), read.input);
    for (const fs::path& f : input.files) inputs.push_back(DescribeInput(f));
    imaging::GrayCallback gray_callback;
    VolumeGeometry gray_geometry;
    gray_geometry.shape = input.shape;
    gray_geometry.voxel_size = seg.voxel_size;
    for (int a = 0; a < 3; ++a) {
      gray_geometry.origin[a] = static_cast<double>(input.offset[a]) * seg.voxel_size[a];
    }
    if (keep_gray) {
      gray_callback = [&](const std::vector<float>& gray, float thr, bool bright) {
        imaging::WriteGray(file, gray_geometry, gray, thr, bright);
      };
    }
    result = imaging::Segment(std::move(input), seg, common.progress_mode(), gray_callback);
    imaging::WriteLabels(file, result);
  }
  Provenance provenance;
  provenance.schema = std::string(kLabelsSchema);
  provenance.version = kLabelsVersion;
  provenance.tool = "ct2dem-imaging";
  Json options = seg.ToJson();
  options["common"] = common.ToJson();
  options["roi"] = roi_text;
  options["keep_gray"] = keep_gray;
  options["memory_limit"] = memory_text;
  options["halo"] = halo;
  options["slab_slices"] = slab_slices;
  provenance.options = options;
  provenance.inputs = inputs;
  provenance.fingerprint = common.fingerprint;
  WriteProvenance(file, provenance);
  file.Commit();
  fs::path xdmf = out_path;
  xdmf.replace_extension(".xdmf");
  imaging::WriteXdmf(xdmf, out_path, result.geometry, keep_gray);

  Json summary = result.Summary();
  summary["output"] = out_path.string();
  std::string text = fmt::format(
      "{} grains ({} dropped under {} voxels, {} on the border) from {} markers; threshold {:.6g}"
      "{}, solid fraction {:.3f}\n",
      result.grains.size(), result.dropped, seg.min_voxels, result.on_border, result.markers,
      result.threshold, result.binary_input ? " (binary input)" : "", result.solid_fraction);
  if (!result.binary_input) {
    text += fmt::format("  ring strength {:.3f} of the contrast, {}\n", result.ring_strength,
                        result.rings_corrected ? "corrected"
                        : result.rings_allowed ? "not corrected (kept by --allow-rings)"
                                               : "not corrected");
  }
  if (result.slabs > 0) {
    text += fmt::format("  in {} slabs with a halo of {} slices\n", result.slabs, result.halo);
  }
  double total = 0;
  for (const imaging::PassTime& p : result.timings) {
    text += fmt::format("  {:<14} {:8.3f} s\n", p.name, p.seconds);
    total += p.seconds;
  }
  text += fmt::format("  {:<14} {:8.3f} s\nwrote {}", "total", total, out_path.string());
  PrintSummary(common, summary, text);
  return 0;
}

}  // namespace ct2dem
