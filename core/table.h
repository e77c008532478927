#pragma once
/// @file Column tables in HDF5: one dataset per column, one row per item ([N] or [N][K]),
/// as used by every `/grains` group. Shapes are checked on read, so a misshaped file gets a
/// SchemaError naming the dataset and both shapes.

#include <array>
#include <span>
#include <string_view>
#include <vector>

#include "core/h5.h"

namespace ct2dem::table {

/// Storage options for a column of `rows` rows: compressed when it is large.
inline h5::DatasetOptions ColumnOptions(uint64_t rows) {
  h5::DatasetOptions o;
  if (rows >= 4096) o.deflate = 4;
  return o;
}

/// Writes a scalar column [N].
template <typename T>
void Write(h5::Group& group, std::string_view name, const std::vector<T>& values) {
  group.Write<T>(name, std::span<const T>(values), {values.size()}, ColumnOptions(values.size()));
}

/// Writes a vector column [N][K]. `compress = false` stores it uncompressed whatever its size:
/// for full-precision coordinates, which deflate only ~1.2:1 at a high CPU cost (mesh vertices:
/// 16 % of the shape stage's CPU time, bench/shape/RESULTS.md).
template <typename T, size_t K>
void Write(h5::Group& group, std::string_view name, const std::vector<std::array<T, K>>& values,
           bool compress = true) {
  std::span<const T> flat(values.empty() ? nullptr : values.front().data(), values.size() * K);
  group.Write<T>(name, flat, {values.size(), K},
                 compress ? ColumnOptions(values.size()) : h5::DatasetOptions{});
}

/// Reads a scalar column and checks it has `rows` rows (0 = any).
template <typename T>
std::vector<T> Read(const h5::Group& group, std::string_view name, uint64_t rows = 0) {
  return group.ReadChecked<T>(name, {rows});
}

/// Reads a vector column [rows][K].
template <typename T, size_t K>
std::vector<std::array<T, K>> ReadArray(const h5::Group& group, std::string_view name,
                                        uint64_t rows = 0) {
  std::vector<T> flat = group.ReadChecked<T>(name, {rows, K});
  std::vector<std::array<T, K>> out(flat.size() / K);
  for (size_t i = 0; i < out.size(); ++i) {
    for (size_t k = 0; k < K; ++k) out[i][k] = flat[i * K + k];
  }
  return out;
}

/// Number of rows of column `name` (its first extent).
inline uint64_t Rows(const h5::Group& group, std::string_view name) {
  h5::Dims d = group.OpenDataset(name).dims();
  return d.empty() ? 0 : d[0];
}

}  // namespace ct2dem::table
