#include "imaging/phantom/internal/render.h"

#include <algorithm>
#include <cmath>

#include "imaging/phantom/internal/random.h"

namespace ct2dem::phantom::internal {
namespace {

struct Box {
  int lo[3], hi[3];
  double reach;  // voxels: points farther than this from the centre are outside
  double band;   // voxels: radial band around the surface treated as boundary
};

}  // namespace

int64_t Rasterize(const std::vector<Grain>& grains, const Dims3& dims, const ShEvaluator& eval,
                  int supersampling, std::vector<uint32_t>& labels, std::vector<float>& fraction) {
  labels.assign(dims.count(), 0);
  fraction.assign(dims.count(), 0.0f);
  const int n_dims[3] = {dims.nx, dims.ny, dims.nz};
  std::vector<Box> boxes(grains.size());
  std::vector<std::vector<int>> by_slice(static_cast<size_t>(dims.nz));
  for (size_t i = 0; i < grains.size(); ++i) {
    const Grain& g = grains[i];
    Box& b = boxes[i];
    // A voxel the surface cuts has its centre within √3/2 of the surface (Euclidean); along the
    // ray that is at most √3/2 · √(1 + tan²α), α the angle between normal and ray.
    b.band = 0.8661 * std::sqrt(1.0 + g.table.max_tan() * g.table.max_tan()) +
             g.scale * g.table.tolerance();
    b.reach = g.scale * g.table.max_radius() + b.band;
    for (int k = 0; k < 3; ++k) {
      b.lo[k] =
          std::max(0, static_cast<int>(std::floor(g.centre[static_cast<size_t>(k)] - b.reach)));
      b.hi[k] = std::min(n_dims[k] - 1,
                         static_cast<int>(std::ceil(g.centre[static_cast<size_t>(k)] + b.reach)));
    }
    for (int z = b.lo[2]; z <= b.hi[2]; ++z)
      by_slice[static_cast<size_t>(z)].push_back(static_cast<int>(i));
  }
  const int k = std::max(1, supersampling);
  std::vector<double> sub(static_cast<size_t>(k));
  for (int a = 0; a < k; ++a) sub[static_cast<size_t>(a)] = (a + 0.5) / k - 0.5;
  const float inv_k3 = 1.0f / static_cast<float>(k * k * k);
  int64_t conflicts = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : conflicts)
  for (int z = 0; z < dims.nz; ++z) {
    for (int gi : by_slice[static_cast<size_t>(z)]) {
      const Grain& g = grains[static_cast<size_t>(gi)];
      const Box& b = boxes[static_cast<size_t>(gi)];
      const uint32_t id = static_cast<uint32_t>(gi) + 1;
      const double s = g.scale;
      const double inner = s * g.table.min_radius() - b.band;
      const double inner2 = inner > 0 ? inner * inner : -1.0;
      const double tol = s * g.table.tolerance();
      const double dz = z - g.centre[2];
      for (int y = b.lo[1]; y <= b.hi[1]; ++y) {
        const double dy = y - g.centre[1];
        const double rem = b.reach * b.reach - dz * dz - dy * dy;
        if (rem < 0) continue;
        const double xr = std::sqrt(rem);
        const int x0 = std::max(b.lo[0], static_cast<int>(std::ceil(g.centre[0] - xr)));
        const int x1 = std::min(b.hi[0], static_cast<int>(std::floor(g.centre[0] + xr)));
        for (int x = x0; x <= x1; ++x) {
          const double dx = x - g.centre[0];
          const double dd = dx * dx + dy * dy + dz * dz;
          const size_t v = dims.Index(x, y, z);
          bool inside;
          float frac;
          if (dd < inner2) {
            inside = true;
            frac = 1.0f;
          } else {
            const double rr = std::sqrt(dd);
            const double rd = rr - s * g.table.Lookup(dx, dy, dz);
            if (rd > b.band) continue;
            if (rd < -b.band) {
              inside = true;
              frac = 1.0f;
            } else {
              // The voxel-centre rule on the exact surface when the table cannot decide.
              if (std::abs(rd) <= tol) {
                inside = rr < g.ExactRadius(eval, {dx / rr, dy / rr, dz / rr});
              } else {
                inside = rd < 0;
              }
              int count = 0;
              for (int c = 0; c < k; ++c) {
                const double pz = dz + sub[static_cast<size_t>(c)];
                for (int bb = 0; bb < k; ++bb) {
                  const double py = dy + sub[static_cast<size_t>(bb)];
                  for (int a = 0; a < k; ++a) {
                    const double px = dx + sub[static_cast<size_t>(a)];
                    const double r2 = px * px + py * py + pz * pz;
                    const double rt = s * g.table.Lookup(px, py, pz);
                    if (r2 < rt * rt) ++count;
                  }
                }
              }
              frac = static_cast<float>(count) * inv_k3;
            }
          }
          if (inside) {
            if (labels[v] != 0 && labels[v] != id) ++conflicts;
            labels[v] = id;
          }
          fraction[v] = std::min(1.0f, fraction[v] + frac);
        }
      }
    }
  }
  return conflicts;
}

void GaussianBlur(std::vector<float>& vol, const Dims3& d, double sigma) {
  if (sigma <= 0) return;
  const int radius = static_cast<int>(std::ceil(3.0 * sigma));
  std::vector<float> w(static_cast<size_t>(2 * radius + 1));
  double sum = 0;
  for (int i = -radius; i <= radius; ++i) {
    const double v = std::exp(-0.5 * i * i / (sigma * sigma));
    w[static_cast<size_t>(i + radius)] = static_cast<float>(v);
    sum += v;
  }
  for (float& v : w) v = static_cast<float>(v / sum);
  std::vector<float> tmp(vol.size());
  // x: along rows.
#pragma omp parallel for schedule(static)
  for (int z = 0; z < d.nz; ++z) {
    for (int y = 0; y < d.ny; ++y) {
      const float* in = vol.data() + d.Index(0, y, z);
      float* out = tmp.data() + d.Index(0, y, z);
      for (int x = 0; x < d.nx; ++x) {
        float acc = 0;
        for (int i = -radius; i <= radius; ++i) {
          acc += w[static_cast<size_t>(i + radius)] * in[std::clamp(x + i, 0, d.nx - 1)];
        }
        out[x] = acc;
      }
    }
  }
  // y: whole rows at a time (contiguous inner loop).
#pragma omp parallel for schedule(static)
  for (int z = 0; z < d.nz; ++z) {
    for (int y = 0; y < d.ny; ++y) {
      float* out = vol.data() + d.Index(0, y, z);
      std::fill(out, out + d.nx, 0.0f);
      for (int i = -radius; i <= radius; ++i) {
        const float* in = tmp.data() + d.Index(0, std::clamp(y + i, 0, d.ny - 1), z);
        const float wi = w[static_cast<size_t>(i + radius)];
        for (int x = 0; x < d.nx; ++x) out[x] += wi * in[x];
      }
    }
  }
  // z: whole rows again.
#pragma omp parallel for schedule(static)
  for (int z = 0; z < d.nz; ++z) {
    for (int y = 0; y < d.ny; ++y) {
      float* out = tmp.data() + d.Index(0, y, z);
      std::fill(out, out + d.nx, 0.0f);
      for (int i = -radius; i <= radius; ++i) {
        const float* in = vol.data() + d.Index(0, y, std::clamp(z + i, 0, d.nz - 1));
        const float wi = w[static_cast<size_t>(i + radius)];
        for (int x = 0; x < d.nx; ++x) out[x] += wi * in[x];
      }
    }
  }
  vol.swap(tmp);
}

std::vector<uint16_t> RenderGrey(const std::vector<float>& fraction, const Dims3& d,
                                 const GreyParameters& p) {
  const double contrast = p.solid - p.pore;
  std::vector<float> vol(fraction.size());
  for (size_t i = 0; i < vol.size(); ++i) vol[i] = fraction[i];
  GaussianBlur(vol, d, p.blur);
  // Rings: sparse random offsets per integer radius (a miscalibrated detector pixel draws one
  // ring in every slice), interpolated linearly in between.
  const double cx = p.cylinder ? p.cx : 0.5 * (d.nx - 1);
  const double cy = p.cylinder ? p.cy : 0.5 * (d.ny - 1);
  const double r_ref = p.cylinder ? p.fov_radius : std::hypot(0.5 * d.nx, 0.5 * d.ny);
  std::vector<double> ring(static_cast<size_t>(std::ceil(std::hypot(d.nx, d.ny))) + 2, 0.0);
  if (p.rings > 0) {
    Rng rng(StreamSeed(p.seed, Stream::kRings, 0));
    for (double& a : ring) {
      const double u = rng.Uniform();
      const double n = rng.Normal();
      a = u < 0.2 ? n : 0.0;
    }
  }
  const double max_grey = p.bits == 16 ? 65535.0 : 255.0;
  const double noise_sigma = p.snr > 0 ? contrast / p.snr : 0.0;
  std::vector<uint16_t> grey(fraction.size());
#pragma omp parallel for schedule(static)
  for (int z = 0; z < d.nz; ++z) {
    Rng rng(StreamSeed(p.seed, Stream::kNoise, static_cast<uint64_t>(z)));
    for (int y = 0; y < d.ny; ++y) {
      for (int x = 0; x < d.nx; ++x) {
        const size_t v = d.Index(x, y, z);
        const double rho = std::hypot(x - cx, y - cy);
        double g;
        if (p.cylinder && rho > p.fov_radius) {
          g = p.pore;  // outside the field of view: the reconstruction mask, no noise
        } else {
          double f = vol[v];
          // Beam hardening: the attenuation of the solid reads lower towards the axis.
          if (p.cupping > 0)
            f *= 1.0 - p.cupping * (1.0 - std::min(1.0, rho * rho / (r_ref * r_ref)));
          g = p.pore + contrast * f;
          if (p.rings > 0) {
            const size_t k = static_cast<size_t>(rho);
            const double t = rho - static_cast<double>(k);
            g += p.rings * contrast * ((1 - t) * ring[k] + t * ring[k + 1]);
          }
          if (noise_sigma > 0) g += noise_sigma * rng.Normal();
        }
        grey[v] = static_cast<uint16_t>(std::clamp(std::round(g), 0.0, max_grey));
      }
    }
  }
  return grey;
}

}  // namespace ct2dem::phantom::internal
