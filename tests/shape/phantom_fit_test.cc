// Issue 4's accuracy criterion on phantom grains ≥ 30 voxels across: volume error ≤ 1 % and
// sphericity error ≤ 0.02 against the exact truth (SH surfaces of imaging/phantom).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "imaging/phantom/phantom.h"
#include "shape/grain_fit.h"

namespace ct2dem::shape {
namespace {

// Cuts grain `g`'s bbox + margin out of the phantom's volumes.
GrainBox Cut(const phantom::Phantom& ph, const GrainRecord& g, int margin, bool with_grey) {
  GrainBox b;
  b.id = g.id;
  const auto& geo = ph.geometry;
  const std::array<int64_t, 3> dims{static_cast<int64_t>(geo.nx()), static_cast<int64_t>(geo.ny()),
                                    static_cast<int64_t>(geo.nz())};
  std::array<int64_t, 3> hi{};
  for (size_t a = 0; a < 3; ++a) {
    b.offset[a] = std::max<int64_t>(0, g.bbox_min[a] - margin);
    hi[a] = std::min<int64_t>(dims[a] - 1, g.bbox_max[a] + margin);
    b.size[a] = hi[a] - b.offset[a] + 1;
  }
  for (int64_t z = b.offset[2]; z <= hi[2]; ++z)
    for (int64_t y = b.offset[1]; y <= hi[1]; ++y)
      for (int64_t x = b.offset[0]; x <= hi[0]; ++x) {
        const size_t k =
            geo.Index(static_cast<uint64_t>(x), static_cast<uint64_t>(y), static_cast<uint64_t>(z));
        b.labels.push_back(ph.labels[k]);
        if (with_grey) b.gray.push_back(static_cast<float>(ph.grey[k]));
      }
  b.threshold = 0.5 * (ph.pore_grey + ph.solid_grey);
  b.solid_is_bright = ph.solid_grey > ph.pore_grey;
  b.voxel_size = geo.voxel_size;
  b.origin = geo.origin;
  return b;
}

// Voxel-centre labels (smoothed mask) and the rendered grey volume (partial volume, blur 1 voxel
// by default, noise at SNR 10). Tolerances are the issue's.
TEST(PhantomFit, GrainsOf30VoxelsMatchTruth) {
  phantom::PhantomOptions po;
  po.size = 80;
  po.grains = 10;
  po.min_solid_fraction = 0.3;  // few grains in a small cylinder jam early; density is not tested
  po.seed = 5;
  const phantom::Phantom ph = phantom::GeneratePhantom(po);
  TransformCache cache;
  FitOptions opt;
  opt.gray_blur = po.blur;
  int tested = 0;
  double worst_v[2] = {0, 0}, worst_s[2] = {0, 0};
  for (size_t i = 0; i < ph.grain_table.size(); ++i) {
    const GrainRecord& g = ph.grain_table[i];
    const TruthGrain& t = ph.grains[i];
    ASSERT_EQ(g.id, t.id);
    const double d_vox = t.equivalent_diameter / ph.geometry.voxel_size[0];
    if (g.touches_border || d_vox < 30) continue;
    ++tested;
    const double t_sph = std::cbrt(36 * std::numbers::pi * t.volume * t.volume) / t.area;
    for (int grey = 0; grey < 2; ++grey) {
      const GrainFit f = FitGrain(Cut(ph, g, BoxMargin(opt), grey != 0), opt, cache);
      const double ev = f.record.volume / t.volume - 1, es = f.record.sphericity - t_sph;
      worst_v[grey] = std::max(worst_v[grey], std::abs(ev));
      worst_s[grey] = std::max(worst_s[grey], std::abs(es));
      EXPECT_LE(std::abs(ev), 0.01)
          << "grain " << g.id << (grey ? " grey" : " mask") << ", D = " << d_vox << " voxels";
      EXPECT_LE(std::abs(es), 0.02) << "grain " << g.id << (grey ? " grey" : " mask");
    }
  }
  std::cerr << "phantom: " << tested << " grains ≥ 30 voxels; worst volume error mask "
            << 100 * worst_v[0] << " %, grey " << 100 * worst_v[1] << " %; worst sphericity error "
            << worst_s[0] << ", " << worst_s[1] << "\n";
  EXPECT_GE(tested, 3);
}

}  // namespace
}  // namespace ct2dem::shape
