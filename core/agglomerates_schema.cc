#include "core/agglomerates_schema.h"

#include <fmt/format.h>

#include <algorithm>
#include <unordered_set>

#include "core/error.h"
#include "core/table.h"

namespace ct2dem {

void WriteAgglomerates(h5::Group& root, const std::vector<Agglomerate>& aggs,
                       double radius_multiplier) {
  const size_t n = aggs.size();
  std::vector<uint64_t> boff(n + 1, 0), poff(n + 1, 0);
  for (size_t i = 0; i < n; ++i) {
    const Agglomerate& a = aggs[i];
    if (a.positions.size() != a.radii.size() || a.bonds.size() != a.bond_radii.size()) {
      throw Error(fmt::format("agglomerates: grain {} has mismatched ball or bond arrays", a.id));
    }
    boff[i + 1] = boff[i] + a.radii.size();
    poff[i + 1] = poff[i] + a.bonds.size();
  }
  if (boff[n] > UINT32_MAX) throw Error("agglomerates: more than 2^32 balls");
  std::vector<std::array<double, 3>> pos;
  std::vector<double> rad, brad;
  std::vector<uint32_t> grain;
  std::vector<std::array<uint32_t, 2>> pairs;
  pos.reserve(boff[n]);
  rad.reserve(boff[n]);
  grain.reserve(boff[n]);
  pairs.reserve(poff[n]);
  brad.reserve(poff[n]);
  for (size_t i = 0; i < n; ++i) {
    const Agglomerate& a = aggs[i];
    pos.insert(pos.end(), a.positions.begin(), a.positions.end());
    rad.insert(rad.end(), a.radii.begin(), a.radii.end());
    grain.insert(grain.end(), a.radii.size(), static_cast<uint32_t>(i));
    const auto base = static_cast<uint32_t>(boff[i]);
    for (const auto& b : a.bonds) {
      if (b[0] >= a.radii.size() || b[1] >= a.radii.size()) {
        throw Error(fmt::format("agglomerates: grain {} bond refers to a missing ball", a.id));
      }
      pairs.push_back({base + b[0], base + b[1]});
    }
    brad.insert(brad.end(), a.bond_radii.begin(), a.bond_radii.end());
  }
  h5::Group balls = root.RequireGroup("balls");
  table::Write(balls, "position", pos);
  table::Write(balls, "radius", rad);
  table::Write(balls, "grain", grain);
  h5::Group bonds = root.RequireGroup("bonds");
  table::Write(bonds, "pairs", pairs);
  table::Write(bonds, "radius", brad);
  bonds.SetAttribute("radius_multiplier", radius_multiplier);

  auto column = [&](auto member) {
    using T = std::decay_t<decltype(aggs[0].*member)>;
    std::vector<T> v(n);
    for (size_t i = 0; i < n; ++i) v[i] = aggs[i].*member;
    return v;
  };
  h5::Group g = root.RequireGroup("grains");
  table::Write(g, "id", column(&Agglomerate::id));
  table::Write(g, "control_of", column(&Agglomerate::control_of));
  table::Write(g, "ball_offset", boff);
  table::Write(g, "bond_offset", poff);
  table::Write(g, "centroid", column(&Agglomerate::centroid));
  auto rot = column(&Agglomerate::rotation);
  g.Write<double>("rotation", std::span<const double>(rot.empty() ? nullptr : rot[0].data(), n * 9),
                  {n, 3, 3});
  table::Write(g, "grain_volume", column(&Agglomerate::grain_volume));
  table::Write(g, "equivalent_diameter", column(&Agglomerate::equivalent_diameter));
  table::Write(g, "solid_fraction", column(&Agglomerate::solid_fraction));
  table::Write(g, "coordination", column(&Agglomerate::coordination));
  table::Write(g, "volume_error", column(&Agglomerate::volume_error));
  table::Write(g, "hausdorff", column(&Agglomerate::hausdorff));
  table::Write(g, "rms_distance", column(&Agglomerate::rms_distance));
  table::Write(g, "r_min", column(&Agglomerate::r_min));
  table::Write(g, "r_max", column(&Agglomerate::r_max));
  table::Write(g, "max_overlap", column(&Agglomerate::max_overlap));
  table::Write(g, "fabric", column(&Agglomerate::fabric));
  table::Write(g, "removed_balls", column(&Agglomerate::removed_balls));
}

std::vector<Agglomerate> ReadAgglomerates(const h5::Group& root, const std::vector<uint32_t>& ids,
                                          bool with_controls, double* radius_multiplier) {
  h5::Group g = root.OpenGroup("grains");
  const uint64_t n = table::Rows(g, "id");
  auto id = table::Read<uint32_t>(g, "id", n);
  auto control = table::Read<uint32_t>(g, "control_of", n);
  auto boff = table::Read<uint64_t>(g, "ball_offset", n + 1);
  auto poff = table::Read<uint64_t>(g, "bond_offset", n + 1);
  std::vector<size_t> rows;
  std::unordered_set<uint32_t> want(ids.begin(), ids.end()), found;
  for (size_t i = 0; i < n; ++i) {
    if (!with_controls && control[i] != 0) continue;
    if (!want.empty() && !want.count(id[i])) continue;
    rows.push_back(i);
    found.insert(id[i]);
  }
  for (uint32_t w : ids) {
    if (!found.count(w)) {
      throw InvalidArgument(fmt::format(
          "{}: grain {} has no agglomerate in the file ({} agglomerates)", root.file_path(), w, n));
    }
  }
  auto centroid = table::ReadArray<double, 3>(g, "centroid", n);
  auto rotation = g.ReadChecked<double>("rotation", {n, 3, 3});
  auto col = [&](const char* name) { return table::Read<double>(g, name, n); };
  auto gvol = col("grain_volume"), eqd = col("equivalent_diameter"), sf = col("solid_fraction"),
       coord = col("coordination"), verr = col("volume_error"), haus = col("hausdorff"),
       rms = col("rms_distance"), rmin = col("r_min"), rmax = col("r_max"),
       ovl = col("max_overlap");
  auto fabric = table::ReadArray<double, 3>(g, "fabric", n);
  auto removed = table::Read<int64_t>(g, "removed_balls", n);
  h5::Group balls = root.OpenGroup("balls");
  h5::Group bonds = root.OpenGroup("bonds");
  const uint64_t nb = table::Rows(balls, "radius");
  const uint64_t np = table::Rows(bonds, "radius");
  if (boff[n] != nb || poff[n] != np) {
    throw SchemaError(fmt::format("{}: offsets end at {} balls / {} bonds but the file has {} / {}",
                                  root.file_path(), boff[n], poff[n], nb, np));
  }
  h5::Dataset pos_ds = balls.OpenDataset("position");
  h5::Group::CheckShape(pos_ds, {nb, 3});
  h5::Dataset rad_ds = balls.OpenDataset("radius");
  h5::Dataset pair_ds = bonds.OpenDataset("pairs");
  h5::Group::CheckShape(pair_ds, {np, 2});
  h5::Dataset brad_ds = bonds.OpenDataset("radius");
  if (radius_multiplier) *radius_multiplier = bonds.Get<double>("radius_multiplier");
  std::vector<Agglomerate> out;
  out.reserve(rows.size());
  for (size_t i : rows) {
    Agglomerate a;
    a.id = id[i];
    a.control_of = control[i];
    a.centroid = centroid[i];
    std::copy_n(rotation.begin() + static_cast<std::ptrdiff_t>(i * 9), 9, a.rotation.begin());
    a.grain_volume = gvol[i];
    a.equivalent_diameter = eqd[i];
    a.solid_fraction = sf[i];
    a.coordination = coord[i];
    a.volume_error = verr[i];
    a.hausdorff = haus[i];
    a.rms_distance = rms[i];
    a.r_min = rmin[i];
    a.r_max = rmax[i];
    a.max_overlap = ovl[i];
    a.fabric = fabric[i];
    a.removed_balls = removed[i];
    if (boff[i + 1] < boff[i] || poff[i + 1] < poff[i]) {
      throw SchemaError(fmt::format("{}: offsets decrease at grain {}", root.file_path(), a.id));
    }
    const uint64_t b0 = boff[i], bn = boff[i + 1] - boff[i];
    const uint64_t p0 = poff[i], pn = poff[i + 1] - poff[i];
    a.positions.resize(bn);
    a.radii.resize(bn);
    a.bonds.resize(pn);
    a.bond_radii.resize(pn);
    if (bn) {
      pos_ds.ReadSlab<double>({b0, 0}, {bn, 3}, std::span<double>(a.positions[0].data(), bn * 3));
      rad_ds.ReadSlab<double>({b0}, {bn}, std::span<double>(a.radii));
    }
    if (pn) {
      pair_ds.ReadSlab<uint32_t>({p0, 0}, {pn, 2}, std::span<uint32_t>(a.bonds[0].data(), pn * 2));
      brad_ds.ReadSlab<double>({p0}, {pn}, std::span<double>(a.bond_radii));
    }
    for (auto& b : a.bonds) {
      if (b[0] < b0 || b[1] < b0 || b[0] - b0 >= bn || b[1] - b0 >= bn) {
        throw SchemaError(
            fmt::format("{}: grain {} has a bond to a ball outside it", root.file_path(), a.id));
      }
      b[0] -= static_cast<uint32_t>(b0);
      b[1] -= static_cast<uint32_t>(b0);
    }
    out.push_back(std::move(a));
  }
  return out;
}

h5::File OpenAgglomeratesFile(const std::filesystem::path& path) {
  h5::File file = h5::File::Open(path);
  CheckSchema(file, kAgglomeratesSchema, kAgglomeratesVersion);
  return file;
}

}  // namespace ct2dem
