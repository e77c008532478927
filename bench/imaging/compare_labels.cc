// compare_labels A.h5 B.h5: how two labels.h5 files of the same volume agree (e.g. slab
// processing against in memory): grain counts, grains of A matched one-to-one in B at IoU ≥ 0.95
// and ≥ 0.8, and the fraction of voxels with the same label after matching ids.
#include <fmt/format.h>

#include <iostream>
#include <unordered_map>

#include "core/cli.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/labels_schema.h"
#include "imaging/evaluate.h"

namespace {

int Compare(int argc, char** argv) {
  if (argc != 3) throw ct2dem::InvalidArgument("usage: compare_labels A.h5 B.h5");
  std::vector<uint32_t> v[2];
  for (int k = 0; k < 2; ++k) {
    ct2dem::RequireInputFile(k == 0 ? "A" : "B", argv[k + 1]);
    ct2dem::h5::File f = ct2dem::OpenLabelsFile(argv[k + 1]);
    v[k] = f.OpenDataset("labels").Read<uint32_t>();
  }
  if (v[0].size() != v[1].size()) {
    throw ct2dem::InvalidArgument("compare_labels: the two label volumes differ in size");
  }
  const auto m95 = ct2dem::imaging::MatchLabels(v[0], v[1], 0.95);
  const auto m80 = ct2dem::imaging::MatchLabels(v[0], v[1], 0.8);
  // Identical up to renumbering: every label of A maps to one label of B.
  std::unordered_map<uint32_t, uint32_t> map;
  uint64_t same = 0;
  for (size_t i = 0; i < v[0].size(); ++i) {
    auto [it, fresh] = map.try_emplace(v[0][i], v[1][i]);
    same += it->second == v[1][i];
  }
  std::cout << fmt::format(
      "{{\"grains_a\": {}, \"grains_b\": {}, \"matched_iou095\": {}, \"matched_iou08\": {}, "
      "\"fraction_matched_iou095\": {:.5f}, \"voxels_same_up_to_relabel\": {:.6f}}}\n",
      m95.truth_grains, m95.found_grains, m95.matched, m80.matched, m95.matched_fraction(),
      static_cast<double>(same) / static_cast<double>(v[0].size()));
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("compare_labels", argc, argv, Compare); }
