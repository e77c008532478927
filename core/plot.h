#pragma once
/// @file PNG line and scatter plots for reports and benchmarks (library `ct2dem_plot`, drawn with
/// OpenCV). Small on purpose: x–y series, linear or log axes, a legend. Text is drawn with
/// OpenCV's Hershey font, which has ASCII only: write "sigma", "um", not Greek letters.

#include <filesystem>
#include <string>
#include <vector>

namespace ct2dem::plot {

/// How a series is drawn.
enum class Style { kLine, kMarkers, kLineMarkers };

/// One x–y series. Points with a non-finite coordinate (or ≤ 0 on a log axis) are skipped and
/// break the line there.
struct Series {
  std::string label;
  std::vector<double> x, y;
  Style style = Style::kLine;
};

/// A figure.
struct Figure {
  std::string title, x_label, y_label;
  bool log_x = false, log_y = false;
  std::vector<Series> series;
  int width = 900, height = 600;  ///< pixels
};

/// Draws `figure` and writes it as a PNG (atomically). Throws InvalidArgument when a series has
/// x and y of different lengths or there is no drawable point, IoError when the file cannot be
/// written.
void WritePng(const std::filesystem::path& path, const Figure& figure);

/// "Nice" tick positions covering [lo, hi] (about `target` of them; powers of ten on log axes).
std::vector<double> NiceTicks(double lo, double hi, bool log_axis, int target = 6);

}  // namespace ct2dem::plot
