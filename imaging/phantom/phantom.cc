#include "imaging/phantom/phantom.h"

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "core/h5.h"
#include "core/log.h"
#include "core/provenance.h"
#include "core/sh_basis.h"
#include "imaging/phantom/internal/grain.h"
#include "imaging/phantom/internal/packing.h"
#include "imaging/phantom/internal/render.h"

namespace ct2dem::phantom {
namespace {

namespace fs = std::filesystem;
using internal::Container;
using internal::Grain;
using internal::Vec3;

constexpr double kPi = std::numbers::pi;
// Solid fraction the grading is assumed to jam at when deriving counts and sizes from the
// options before packing (random packings of such grains jam between ~0.55 and 0.62).
constexpr double kAssumedJamFraction = 0.58;
// Cube-map nodes per face edge: interpolation error ~1e-3 of the radius (see RadialTable).
constexpr int kTableNodes = 49;

int NxOf(const PhantomOptions& o) { return o.size; }
int NzOf(const PhantomOptions& o) { return o.size_z > 0 ? o.size_z : o.size; }

Container MakeContainer(const PhantomOptions& o) {
  Container c;
  const int n = NxOf(o), nz = NzOf(o);
  c.cylinder = o.container == "cylinder";
  c.cx = c.cy = 0.5 * (n - 1);
  c.radius = 0.5 * n - 1.5;
  c.lo = {1, 1, 1};
  c.hi = {n - 2.0, n - 2.0, nz - 2.0};
  return c;
}

// Mean of d³ for a lognormal diameter of median d50 and sigma s: d50³ exp(9 s² / 2).
double MeanGrainVolume(const PhantomOptions& o) {
  return kPi / 6.0 * o.d50 * o.d50 * o.d50 * std::exp(4.5 * o.size_spread * o.size_spread);
}

int GrainCount(const PhantomOptions& o) {
  if (o.grains > 0) return o.grains;
  return static_cast<int>(
      std::lround(kAssumedJamFraction * MakeContainer(o).Volume() / MeanGrainVolume(o)));
}

void Require(bool ok, std::string_view option, const std::string& value, std::string_view why) {
  if (!ok) throw InvalidArgument(fmt::format("phantom: {} {}: {}", option, value, why));
}

std::string Num(double v) { return fmt::format("{}", v); }

}  // namespace

void PhantomOptions::Validate() const {
  Require(size >= 16 && size <= 4096, "--size", Num(size), "must be 16..4096 voxels");
  Require(size_z == 0 || (size_z >= 16 && size_z <= 4096), "--size-z", Num(size_z),
          "must be 0 (= --size) or 16..4096 voxels");
  Require(grains >= 0 && grains <= 100000, "--grains", Num(grains), "must be 0..100000");
  Require(std::isfinite(voxel_size) && voxel_size > 0, "--voxel-size", Num(voxel_size),
          "must be > 0 (metres)");
  Require(container == "cylinder" || container == "box", "--container", container,
          "must be 'cylinder' or 'box'");
  Require(std::isfinite(d50) && d50 >= 4, "--d50", Num(d50), "must be ≥ 4 voxels");
  Require(std::isfinite(size_spread) && size_spread >= 0 && size_spread <= 1, "--size-spread",
          Num(size_spread), "must be in [0, 1]");
  Require(std::isfinite(elongation) && elongation >= 0.35 && elongation <= 1, "--elongation",
          Num(elongation), "must be in [0.35, 1]");
  Require(std::isfinite(flatness) && flatness >= 0.35 && flatness <= 1, "--flatness", Num(flatness),
          "must be in [0.35, 1]");
  Require(std::isfinite(roughness) && roughness >= 0 && roughness <= 0.2, "--roughness",
          Num(roughness), "must be in [0, 0.2] (larger makes grains that are not star-shaped)");
  Require(perturbation_degree >= 0 && perturbation_degree <= 10, "--perturbation-degree",
          Num(perturbation_degree), "must be 0..10");
  Require(std::isfinite(min_solid_fraction) && min_solid_fraction >= 0 && min_solid_fraction <= 0.6,
          "--min-solid-fraction", Num(min_solid_fraction),
          "cannot be reached: must be in [0, 0.6] (random packings of these grains jam near "
          "0.55-0.62)");
  Require(supersampling >= 1 && supersampling <= 16, "--supersampling", Num(supersampling),
          "must be 1..16");
  Require(std::isfinite(blur) && blur >= 0 && blur <= 10, "--blur", Num(blur),
          "must be in [0, 10] voxels");
  Require(std::isfinite(snr), "--snr", Num(snr), "must be finite (≤ 0 = no noise)");
  Require(bits == 8 || bits == 16, "--bits", Num(bits), "must be 8 or 16");
  Require(std::isfinite(ring_artifacts) && ring_artifacts >= 0 && ring_artifacts <= 1,
          "--ring-artifacts", Num(ring_artifacts), "must be in [0, 1]");
  Require(std::isfinite(cupping) && cupping >= 0 && cupping <= 0.9, "--cupping", Num(cupping),
          "must be in [0, 0.9]");
  Require(truth_degree >= 8 && truth_degree <= 40, "--truth-degree", Num(truth_degree),
          "must be 8..40");
  // Sizes the packing will reach, estimated before packing.
  const Container c = MakeContainer(*this);
  const int n = GrainCount(*this);
  const double extent = c.cylinder ? std::min(2.0 * c.radius, c.hi[2] - c.lo[2])
                                   : std::min({c.hi[0] - c.lo[0], c.hi[2] - c.lo[2]});
  if (n < 1) {
    throw InvalidArgument(fmt::format(
        "phantom: --d50 {}: grains too big for the container ({:.0f} voxels across)", d50, extent));
  }
  const double d_final = std::cbrt(6.0 / kPi * kAssumedJamFraction * c.Volume() / n /
                                   std::exp(4.5 * size_spread * size_spread));
  const double longest =
      d_final * std::exp(2.0 * size_spread) / std::cbrt(elongation * elongation * flatness);
  if (longest > 0.8 * extent) {
    throw InvalidArgument(fmt::format(
        "phantom: --grains {}: grains too big for the container: {} grains filling it would be "
        "about {:.0f} voxels long, the container is {:.0f} voxels across; use more grains",
        n, n, longest, extent));
  }
  if (d_final < 5) {
    throw InvalidArgument(fmt::format(
        "phantom: --grains {}: too many grains for the container: each would be about {:.1f} "
        "voxels across (at least 5 are needed to resolve a grain); use fewer grains or a larger "
        "--size",
        n, d_final));
  }
}

Json PhantomOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["size"] = size;
  j["size_z"] = size_z;
  j["grains"] = grains;
  j["voxel_size"] = voxel_size;
  j["container"] = container;
  j["d50"] = d50;
  j["size_spread"] = size_spread;
  j["elongation"] = elongation;
  j["flatness"] = flatness;
  j["roughness"] = roughness;
  j["perturbation_degree"] = perturbation_degree;
  j["min_solid_fraction"] = min_solid_fraction;
  j["supersampling"] = supersampling;
  j["blur"] = blur;
  j["snr"] = snr;
  j["bits"] = bits;
  j["ring_artifacts"] = ring_artifacts;
  j["cupping"] = cupping;
  j["seed"] = seed;
  j["truth_degree"] = truth_degree;
  return j;
}

Phantom GeneratePhantom(const PhantomOptions& o, Progress* progress) {
  o.Validate();
  const auto start = std::chrono::steady_clock::now();
  const int nx = NxOf(o), ny = NxOf(o), nz = NzOf(o);
  const Container container = MakeContainer(o);
  const int n = GrainCount(o);
  const int L = o.truth_degree;
  const internal::ShEvaluator eval(L);
  if (progress) progress->Start("phantom", 0);
  auto check = [&](double f) {
    if (progress && !progress->Update(f)) throw Cancelled("phantom: cancelled");
  };

  // Shapes: each grain from its own random stream, so any thread count gives the same grains.
  std::vector<Grain> grains(static_cast<size_t>(n));
  const std::vector<Vec3> coarse_dirs = internal::FibonacciSphere(256);
#pragma omp parallel for schedule(dynamic, 1)
  for (int i = 0; i < n; ++i) {
    Grain& g = grains[static_cast<size_t>(i)];
    internal::Rng rng(
        internal::StreamSeed(o.seed, internal::Stream::kShape, static_cast<uint64_t>(i)));
    g.drawn_diameter = o.d50 * std::exp(o.size_spread * rng.Normal());
    g.shape = internal::DrawShape(g.drawn_diameter, o.elongation, o.flatness, o.roughness,
                                  o.perturbation_degree, rng);
    g.rotation = internal::RandomRotation(rng);
    g.coefficients = internal::FitSh(g.shape, L);
    g.packed = eval.Pack(g.coefficients);
    // 2L + 12 rings: the volume (degree 3L) is exact from 3L/2 + 1 rings; the area converges
    // geometrically and is at round-off well before that.
    const sh::SurfaceMeasures m = sh::MeasureSurface(L, g.coefficients, 2 * L + 12);
    g.volume = m.volume;
    g.area = m.area;
    g.centroid_offset = internal::VolumeCentroid(eval, g.coefficients);
    g.fit_error = internal::FitError(g.shape, g.coefficients, L, 2000);
    g.table.Build(eval, g.coefficients, g.rotation, kTableNodes);
    g.coarse.resize(coarse_dirs.size());
    for (size_t k = 0; k < coarse_dirs.size(); ++k) {
      const double r = g.ExactRadius(eval, coarse_dirs[k]);
      g.coarse[k] = {r * coarse_dirs[k][0], r * coarse_dirs[k][1], r * coarse_dirs[k][2]};
    }
  }
  for (int i = 0; i < n; ++i) {
    if (!(grains[static_cast<size_t>(i)].table.min_radius() > 0)) {
      throw NumericalError(fmt::format(
          "phantom: grain {}: the fitted SH surface has a radius ≤ 0 (not star-shaped); lower "
          "--roughness",
          i + 1));
    }
  }
  check(0.1);
  auto lap = [&](const char* what) {
    LogDebug("{} done at {:.2f} s", what,
             std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  };
  lap("shapes");

  internal::PackingOptions packing;
  const internal::PackingResult packed =
      internal::PackGrains(grains, container, eval, o.seed, packing, progress);
  double solid_volume = 0;
  for (const Grain& g : grains) solid_volume += g.volume * g.scale * g.scale * g.scale;
  const double solid_fraction = solid_volume / container.Volume();
  if (solid_fraction < o.min_solid_fraction) {
    throw InvalidArgument(fmt::format(
        "phantom: --min-solid-fraction {}: cannot be reached: the packing of {} grains jammed at "
        "solid fraction {:.3f}",
        o.min_solid_fraction, grains.size(), solid_fraction));
  }
  check(0.7);
  lap("packing");

  Phantom p;
  p.geometry.shape = {static_cast<uint64_t>(nz), static_cast<uint64_t>(ny),
                      static_cast<uint64_t>(nx)};
  p.geometry.voxel_size = {o.voxel_size, o.voxel_size, o.voxel_size};
  p.geometry.origin = {0, 0, 0};
  const internal::Dims3 dims{nx, ny, nz};
  std::vector<float> fraction;
  const int64_t conflicts =
      internal::Rasterize(grains, dims, eval, o.supersampling, p.labels, fraction);
  if (conflicts > 0) {
    throw NumericalError(
        fmt::format("phantom: {} voxel centres lie inside two grains: the non-overlap check failed",
                    conflicts));
  }
  check(0.85);
  lap("rasterisation");

  // Grain table from the true labels (labels.h5 conventions).
  const double h = o.voxel_size;
  const size_t ng = grains.size();
  std::vector<int64_t> count(ng, 0);
  std::vector<std::array<int64_t, 3>> sum(ng, {0, 0, 0});
  std::vector<std::array<int64_t, 3>> bmin(ng, {INT64_MAX, INT64_MAX, INT64_MAX});
  std::vector<std::array<int64_t, 3>> bmax(ng, {-1, -1, -1});
  std::vector<char> border(ng, 0);
  const double fov = 0.5 * std::min(nx, ny);
  for (int z = 0; z < nz; ++z) {
    for (int y = 0; y < ny; ++y) {
      for (int x = 0; x < nx; ++x) {
        const uint32_t id = p.labels[dims.Index(x, y, z)];
        if (id == 0) continue;
        const size_t k = id - 1;
        ++count[k];
        const int64_t c[3] = {x, y, z};
        for (int a = 0; a < 3; ++a) {
          sum[k][a] += c[a];
          bmin[k][a] = std::min(bmin[k][a], c[a]);
          bmax[k][a] = std::max(bmax[k][a], c[a]);
        }
        if (x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1 ||
            (container.cylinder && std::hypot(x - container.cx, y - container.cy) > fov - 1.0)) {
          border[k] = 1;
        }
      }
    }
  }
  p.grain_table.resize(ng);
  p.grains.resize(ng);
  p.fit_error.resize(ng);
  std::vector<double> diameters(ng);
  for (size_t i = 0; i < ng; ++i) {
    const Grain& g = grains[i];
    GrainRecord& r = p.grain_table[i];
    r.id = static_cast<uint32_t>(i + 1);
    r.voxel_count = count[i];
    r.bbox_min = bmin[i];
    r.bbox_max = bmax[i];
    for (int a = 0; a < 3; ++a) {
      r.centroid[a] = count[i] > 0 ? h * static_cast<double>(sum[i][a]) / count[i] : 0.0;
    }
    r.equivalent_diameter = std::cbrt(6.0 * count[i] * h * h * h / kPi);
    r.touches_border = border[i] != 0;

    TruthGrain& t = p.grains[i];
    const double s = g.scale;
    t.id = r.id;
    for (int a = 0; a < 3; ++a) t.centroid[a] = h * g.centre[a];
    const internal::Mat3& R = g.rotation;
    for (int a = 0; a < 3; ++a) {
      const double off = R[3 * a] * g.centroid_offset[0] + R[3 * a + 1] * g.centroid_offset[1] +
                         R[3 * a + 2] * g.centroid_offset[2];
      t.volume_centroid[a] = h * (g.centre[a] + s * off);
    }
    t.rotation = R;
    t.volume = g.volume * s * s * s * h * h * h;
    t.area = g.area * s * s * h * h;
    t.equivalent_diameter = std::cbrt(6.0 * t.volume / kPi);
    for (int a = 0; a < 3; ++a) t.semi_axes[a] = g.shape.semi_axes[a] * s * h;
    t.coefficients.resize(g.coefficients.size());
    for (size_t k = 0; k < g.coefficients.size(); ++k)
      t.coefficients[k] = g.coefficients[k] * s * h;
    p.fit_error[i] = g.fit_error * s * h;
    diameters[i] = t.equivalent_diameter;
  }

  // Grey levels: a quarter and three quarters of the range, leaving room for noise and blur.
  p.pore_grey = o.bits == 16 ? 16384 : 64;
  p.solid_grey = o.bits == 16 ? 49152 : 192;
  internal::GreyParameters gp;
  gp.pore = p.pore_grey;
  gp.solid = p.solid_grey;
  gp.blur = o.blur;
  gp.snr = o.snr;
  gp.rings = o.ring_artifacts;
  gp.cupping = o.cupping;
  gp.bits = o.bits;
  gp.cylinder = container.cylinder;
  gp.cx = container.cx;
  gp.cy = container.cy;
  gp.fov_radius = fov;
  gp.seed = o.seed;
  p.grey = internal::RenderGrey(fraction, dims, gp);
  lap("grey");

  p.solid_fraction = solid_fraction;
  p.truth_degree = L;
  p.container_volume = container.Volume() * h * h * h;
  p.scale = packed.scale;
  if (!diameters.empty()) {
    std::vector<double> sorted = diameters;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(ng / 2),
                     sorted.end());
    p.final_d50 = sorted[ng / 2];
  }
  p.neighbours = packed.neighbours;
  int two = 0;
  double total = 0;
  for (int k : p.neighbours) {
    total += k;
    two += k >= 2;
  }
  p.mean_neighbours = ng ? total / static_cast<double>(ng) : 0.0;
  p.fraction_two_neighbours = ng ? static_cast<double>(two) / static_cast<double>(ng) : 0.0;
  p.min_gap = packed.min_gap;
  p.grains_shrunk = packed.shrunk;
  p.grains_rejected = packed.rejected;
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  LogInfo(
      "{} grains, solid fraction {:.3f}, {:.2f} neighbours per grain, {:.0f}% with ≥ 2, "
      "min gap {:.3f} voxels, {} shrunk, {} rejected, {:.1f} s",
      ng, solid_fraction, p.mean_neighbours, 100 * p.fraction_two_neighbours, p.min_gap,
      p.grains_shrunk, p.grains_rejected, seconds);
  if (progress) progress->End();
  return p;
}

void WritePhantom(const Phantom& p, const PhantomOptions& o, const fs::path& dir,
                  bool with_hdf5_grey, const CommonOptions& common) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) {
    throw IoError(
        fmt::format("phantom: cannot create output directory {}: {}", dir.string(), ec.message()));
  }
  const int nx = static_cast<int>(p.geometry.nx()), ny = static_cast<int>(p.geometry.ny()),
            nz = static_cast<int>(p.geometry.nz());
  const fs::path tmp = dir / fmt::format(".slices.tmp-{}", getpid());
  fs::remove_all(tmp, ec);
  fs::create_directory(tmp, ec);
  if (ec) throw IoError(fmt::format("phantom: cannot create {}: {}", tmp.string(), ec.message()));
  try {
    const int depth = o.bits == 16 ? CV_16U : CV_8U;
    int failed = -1;
#pragma omp parallel for schedule(dynamic, 4)
    for (int z = 0; z < nz; ++z) {
      cv::Mat slice(ny, nx, depth);
      const uint16_t* src = p.grey.data() + static_cast<size_t>(z) * nx * ny;
      for (int y = 0; y < ny; ++y) {
        for (int x = 0; x < nx; ++x) {
          const uint16_t v = src[static_cast<size_t>(y) * nx + x];
          if (depth == CV_16U) {
            slice.at<uint16_t>(y, x) = v;
          } else {
            slice.at<uint8_t>(y, x) = static_cast<uint8_t>(v);
          }
        }
      }
      const fs::path file = tmp / fmt::format("slice_{:04d}.tif", z);
      bool ok = false;
      try {
        ok = cv::imwrite(file.string(), slice);
      } catch (const cv::Exception&) {
        ok = false;
      }
      if (!ok) {
#pragma omp critical
        failed = z;
      }
    }
    if (failed >= 0) {
      throw IoError(fmt::format("phantom: cannot write slice {} in {}", failed, tmp.string()));
    }

    h5::File file = h5::File::Create(dir / "truth.h5");
    Json options = o.ToJson();
    options["hdf5_grey"] = with_hdf5_grey;
    WriteProvenance(file, Provenance{std::string(kTruthSchema),
                                     kTruthVersion,
                                     "ct2dem-phantom",
                                     options,
                                     {},
                                     common.fingerprint});
    file.SetAttribute("solid_fraction", p.solid_fraction);
    file.SetAttribute("container", o.container);
    file.SetAttribute("container_volume", p.container_volume);
    file.SetAttribute("packing_scale", p.scale);
    file.SetAttribute("final_d50", p.final_d50);
    file.SetAttribute("mean_neighbours", p.mean_neighbours);
    file.SetAttribute("fraction_two_neighbours", p.fraction_two_neighbours);
    file.SetAttribute("min_gap_voxels", p.min_gap);
    file.SetAttribute("pore_grey", static_cast<int32_t>(p.pore_grey));
    file.SetAttribute("solid_grey", static_cast<int32_t>(p.solid_grey));
    file.SetAttribute("bits", static_cast<int32_t>(o.bits));
    h5::Dataset labels = CreateLabelVolume(file, p.geometry);
    labels.Write(std::span<const uint32_t>(p.labels));
    WriteGrainTable(file, p.grain_table);
    WriteTruthGrains(file, p.grains);
    h5::Group truth = file.OpenGroup("truth");
    truth.Write<double>("fit_error", p.fit_error);
    std::vector<int32_t> neighbours(p.neighbours.begin(), p.neighbours.end());
    truth.Write<int32_t>("neighbours", neighbours);
    if (with_hdf5_grey) {
      h5::DatasetOptions chunked;
      chunked.chunk = {std::min<uint64_t>(64, p.geometry.nz()),
                       std::min<uint64_t>(64, p.geometry.ny()),
                       std::min<uint64_t>(64, p.geometry.nx())};
      chunked.deflate = 4;
      const h5::Dims shape{p.geometry.nz(), p.geometry.ny(), p.geometry.nx()};
      if (o.bits == 16) {
        h5::Dataset ds = file.Write<uint16_t>("slices", p.grey, shape, chunked);
        WriteVolumeGeometry(ds, p.geometry);
      } else {
        std::vector<uint8_t> bytes(p.grey.begin(), p.grey.end());
        h5::Dataset ds = file.Write<uint8_t>("slices", bytes, shape, chunked);
        WriteVolumeGeometry(ds, p.geometry);
      }
    }
    const fs::path slices = dir / "slices";
    fs::remove_all(slices, ec);
    fs::rename(tmp, slices, ec);
    if (ec) {
      throw IoError(fmt::format("phantom: cannot rename {} to {}: {}", tmp.string(),
                                slices.string(), ec.message()));
    }
    file.Commit();
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
}

}  // namespace ct2dem::phantom
