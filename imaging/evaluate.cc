#include "imaging/evaluate.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <unordered_map>

#include "core/error.h"

namespace ct2dem::imaging {
namespace {

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

MatchStats MatchLabels(std::span<const uint32_t> truth, std::span<const uint32_t> found,
                       double min_iou) {
  if (truth.size() != found.size()) throw InvalidArgument("imaging: label volumes differ in size");
  std::unordered_map<uint32_t, uint64_t> size_t_, size_f;
  std::map<std::pair<uint32_t, uint32_t>, uint64_t> inter;
  for (size_t i = 0; i < truth.size(); ++i) {
    const uint32_t a = truth[i], b = found[i];
    if (a) ++size_t_[a];
    if (b) ++size_f[b];
    if (a && b) ++inter[{a, b}];
  }
  MatchStats s;
  s.truth_grains = size_t_.size();
  s.found_grains = size_f.size();
  struct Best {
    uint32_t label = 0;
    double iou = 0;
  };
  std::unordered_map<uint32_t, Best> best_t, best_f;
  std::unordered_map<uint32_t, int> covers_t, covers_f;
  for (const auto& [key, n] : inter) {
    const auto [a, b] = key;
    const double na = static_cast<double>(size_t_[a]), nb = static_cast<double>(size_f[b]);
    const double iou = static_cast<double>(n) / (na + nb - static_cast<double>(n));
    if (iou > best_t[a].iou) best_t[a] = {b, iou};
    if (iou > best_f[b].iou) best_f[b] = {a, iou};
    if (static_cast<double>(n) >= 0.1 * na) ++covers_t[a];
    if (static_cast<double>(n) >= 0.1 * nb) ++covers_f[b];
  }
  std::vector<double> volume_error, ious;
  for (const auto& [a, na] : size_t_) {
    const Best bt = best_t.count(a) ? best_t[a] : Best{};
    ious.push_back(bt.iou);
    if (bt.label && bt.iou >= min_iou && best_f[bt.label].label == a) {
      ++s.matched;
      volume_error.push_back(
          std::abs(static_cast<double>(size_f[bt.label]) - static_cast<double>(na)) /
          static_cast<double>(na));
    }
    if (covers_t[a] >= 2) ++s.over;
  }
  for (const auto& [b, count] : covers_f) {
    if (count >= 2) ++s.under;
  }
  s.median_volume_error = Median(volume_error);
  s.median_iou = Median(ious);
  return s;
}

}  // namespace ct2dem::imaging
