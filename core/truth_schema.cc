#include "core/truth_schema.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "core/sh_basis.h"
#include "core/table.h"

namespace ct2dem {

void WriteTruthGrains(h5::Group& root, const std::vector<TruthGrain>& grains) {
  const size_t n = grains.size();
  size_t ncoef = 1;
  for (const TruthGrain& g : grains) ncoef = std::max(ncoef, g.coefficients.size());
  const int degree = static_cast<int>(std::lround(std::sqrt(static_cast<double>(ncoef)))) - 1;
  if (sh::CoefficientCount(degree) != static_cast<int>(ncoef)) {
    throw Error(fmt::format("truth: {} SH coefficients is not a square", ncoef));
  }
  std::vector<uint32_t> id(n);
  std::vector<std::array<double, 3>> centroid(n), vcentroid(n), axes(n);
  std::vector<std::array<double, 9>> rotation(n);
  std::vector<double> volume(n), area(n), eqd(n), coef(n * ncoef, 0.0);
  for (size_t i = 0; i < n; ++i) {
    const TruthGrain& g = grains[i];
    id[i] = g.id;
    centroid[i] = g.centroid;
    vcentroid[i] = g.volume_centroid;
    rotation[i] = g.rotation;
    volume[i] = g.volume;
    area[i] = g.area;
    eqd[i] = g.equivalent_diameter;
    axes[i] = g.semi_axes;
    std::copy(g.coefficients.begin(), g.coefficients.end(), coef.begin() + i * ncoef);
  }
  h5::Group t = root.RequireGroup("truth");
  table::Write(t, "id", id);
  table::Write(t, "centroid", centroid);
  table::Write(t, "volume_centroid", vcentroid);
  t.Write<double>("rotation",
                  std::span<const double>(rotation.empty() ? nullptr : rotation[0].data(), n * 9),
                  {n, 3, 3});
  table::Write(t, "volume", volume);
  table::Write(t, "area", area);
  table::Write(t, "equivalent_diameter", eqd);
  table::Write(t, "semi_axes", axes);
  h5::Group s = root.RequireGroup("sh");
  h5::Dataset ds = s.Write<double>("coefficients", coef, {n, ncoef});
  ds.SetAttribute("degree", static_cast<int32_t>(degree));
}

std::vector<TruthGrain> ReadTruthGrains(const h5::Group& root, int* degree_out) {
  h5::Group t = root.OpenGroup("truth");
  const uint64_t n = table::Rows(t, "id");
  auto id = table::Read<uint32_t>(t, "id", n);
  auto centroid = table::ReadArray<double, 3>(t, "centroid", n);
  auto vcentroid = table::ReadArray<double, 3>(t, "volume_centroid", n);
  auto rotation = t.ReadChecked<double>("rotation", {n, 3, 3});
  auto volume = table::Read<double>(t, "volume", n);
  auto area = table::Read<double>(t, "area", n);
  auto eqd = table::Read<double>(t, "equivalent_diameter", n);
  auto axes = table::ReadArray<double, 3>(t, "semi_axes", n);
  h5::Dataset cds = root.OpenDataset("sh/coefficients");
  const int degree = cds.Get<int32_t>("degree");
  const uint64_t ncoef = static_cast<uint64_t>(sh::CoefficientCount(degree));
  h5::Group::CheckShape(cds, {n, ncoef});
  std::vector<double> coef = cds.Read<double>();
  std::vector<TruthGrain> out(n);
  for (size_t i = 0; i < n; ++i) {
    TruthGrain& g = out[i];
    g.id = id[i];
    g.centroid = centroid[i];
    g.volume_centroid = vcentroid[i];
    std::copy_n(rotation.begin() + static_cast<std::ptrdiff_t>(i * 9), 9, g.rotation.begin());
    g.volume = volume[i];
    g.area = area[i];
    g.equivalent_diameter = eqd[i];
    g.semi_axes = axes[i];
    g.coefficients.assign(coef.begin() + static_cast<std::ptrdiff_t>(i * ncoef),
                          coef.begin() + static_cast<std::ptrdiff_t>((i + 1) * ncoef));
  }
  if (degree_out) *degree_out = degree;
  return out;
}

}  // namespace ct2dem
