#include "core/plot.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/error.h"

namespace ct2dem::plot {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

// Tableau-like palette (BGR), distinguishable in print.
const cv::Scalar kColors[] = {{180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
                              {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127}};

std::string Ascii(const std::string& text) {
  std::string out;
  for (unsigned char c : text) out += (c >= 32 && c < 127) ? static_cast<char>(c) : '?';
  return out;
}

std::string TickLabel(double v, bool log_axis) {
  if (v == 0) return "0";
  if (log_axis) {
    const double e = std::log10(v);
    if (std::abs(e - std::round(e)) < 1e-9) {
      const int k = static_cast<int>(std::round(e));
      if (k >= -2 && k <= 3) return fmt::format("{:g}", v);
      return fmt::format("1e{}", k);
    }
  }
  const double a = std::abs(v);
  if (a >= 1e5 || a < 1e-3) return fmt::format("{:.2g}", v);
  return fmt::format("{:g}", v);
}

struct Axis {
  double lo = 0, hi = 1;
  bool log = false;
  double T(double v) const { return log ? std::log10(v) : v; }
  double Fraction(double v) const { return (T(v) - T(lo)) / (T(hi) - T(lo)); }
};

bool Usable(double v, bool log_axis) { return std::isfinite(v) && (!log_axis || v > 0); }

}  // namespace

std::vector<double> NiceTicks(double lo, double hi, bool log_axis, int target) {
  std::vector<double> ticks;
  if (!(hi > lo)) return {lo};
  if (log_axis) {
    const int e0 = static_cast<int>(std::floor(std::log10(lo) + 1e-9));
    const int e1 = static_cast<int>(std::ceil(std::log10(hi) - 1e-9));
    const int step = std::max(1, (e1 - e0) / std::max(1, target));
    for (int e = e0; e <= e1; e += step) {
      const double v = std::pow(10.0, e);
      if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) ticks.push_back(v);
    }
    if (ticks.size() < 2) {  // narrow range: fall back to linear ticks
      return NiceTicks(lo, hi, false, target);
    }
    return ticks;
  }
  const double raw = (hi - lo) / std::max(1, target);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  }
  for (double v = std::ceil(lo / step - 1e-9) * step; v <= hi + 1e-9 * step; v += step) {
    ticks.push_back(std::abs(v) < 1e-12 * step ? 0.0 : v);
  }
  return ticks;
}

void WritePng(const std::filesystem::path& path, const Figure& figure) {
  Axis ax{0, 0, figure.log_x}, ay{0, 0, figure.log_y};
  bool any = false;
  double xmin = INFINITY, xmax = -INFINITY, ymin = INFINITY, ymax = -INFINITY;
  for (const Series& s : figure.series) {
    if (s.x.size() != s.y.size()) {
      throw InvalidArgument(fmt::format("plot: {}: series '{}' has {} x and {} y values",
                                        path.string(), s.label, s.x.size(), s.y.size()));
    }
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!Usable(s.x[i], ax.log) || !Usable(s.y[i], ay.log)) continue;
      any = true;
      xmin = std::min(xmin, s.x[i]);
      xmax = std::max(xmax, s.x[i]);
      ymin = std::min(ymin, s.y[i]);
      ymax = std::max(ymax, s.y[i]);
    }
  }
  if (!any) throw InvalidArgument(fmt::format("plot: {}: nothing to draw", path.string()));
  auto pad = [](double& lo, double& hi, bool log_axis) {
    if (log_axis) {
      if (hi / lo < 1.0001) {
        lo /= 2;
        hi *= 2;
      } else {
        const double f = std::pow(hi / lo, 0.04);
        lo /= f;
        hi *= f;
      }
    } else {
      if (hi - lo < 1e-300 * std::max(1.0, std::abs(hi))) {
        const double d = hi == 0 ? 1.0 : std::abs(hi) * 0.1;
        lo -= d;
        hi += d;
      } else {
        const double d = 0.04 * (hi - lo);
        lo -= d;
        hi += d;
      }
    }
  };
  pad(xmin, xmax, ax.log);
  pad(ymin, ymax, ay.log);
  ax.lo = xmin;
  ax.hi = xmax;
  ay.lo = ymin;
  ay.hi = ymax;

  const int w = std::max(300, figure.width), h = std::max(200, figure.height);
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 90, right = 20, top = 45, bottom = 65;
  const cv::Rect plot_area(left, top, w - left - right, h - top - bottom);
  auto px = [&](double x) { return left + ax.Fraction(x) * plot_area.width; };
  auto py = [&](double y) { return top + (1.0 - ay.Fraction(y)) * plot_area.height; };
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);

  for (double t : NiceTicks(ax.lo, ax.hi, ax.log)) {
    const int x = static_cast<int>(std::lround(px(t)));
    cv::line(img, {x, top}, {x, top + plot_area.height}, grid, 1);
    cv::line(img, {x, top + plot_area.height}, {x, top + plot_area.height + 5}, black, 1);
    const std::string label = TickLabel(t, ax.log);
    int base = 0;
    const cv::Size sz = cv::getTextSize(label, kFont, 0.45, 1, &base);
    cv::putText(img, label, {x - sz.width / 2, top + plot_area.height + 20}, kFont, 0.45, black, 1,
                cv::LINE_AA);
  }
  for (double t : NiceTicks(ay.lo, ay.hi, ay.log)) {
    const int y = static_cast<int>(std::lround(py(t)));
    cv::line(img, {left, y}, {left + plot_area.width, y}, grid, 1);
    cv::line(img, {left - 5, y}, {left, y}, black, 1);
    const std::string label = TickLabel(t, ay.log);
    int base = 0;
    const cv::Size sz = cv::getTextSize(label, kFont, 0.45, 1, &base);
    cv::putText(img, label, {left - 8 - sz.width, y + sz.height / 2}, kFont, 0.45, black, 1,
                cv::LINE_AA);
  }
  cv::rectangle(img, plot_area, black, 1);

  cv::Mat area = img(plot_area);
  for (size_t k = 0; k < figure.series.size(); ++k) {
    const Series& s = figure.series[k];
    const cv::Scalar color = kColors[k % std::size(kColors)];
    auto to_area = [&](size_t i) {
      return cv::Point(static_cast<int>(std::lround(px(s.x[i]) - left)),
                       static_cast<int>(std::lround(py(s.y[i]) - top)));
    };
    const bool lines = s.style != Style::kMarkers;
    const bool markers = s.style != Style::kLine;
    bool have_prev = false;
    cv::Point prev;
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!Usable(s.x[i], ax.log) || !Usable(s.y[i], ay.log)) {
        have_prev = false;
        continue;
      }
      const cv::Point p = to_area(i);
      if (lines && have_prev) cv::line(area, prev, p, color, 2, cv::LINE_AA);
      if (markers) cv::circle(area, p, 4, color, 2, cv::LINE_AA);
      prev = p;
      have_prev = true;
    }
  }

  // Title, axis labels, legend.
  int base = 0;
  const std::string title = Ascii(figure.title);
  cv::Size tsz = cv::getTextSize(title, kFont, 0.65, 2, &base);
  cv::putText(img, title, {(w - tsz.width) / 2, 28}, kFont, 0.65, black, 2, cv::LINE_AA);
  const std::string xl = Ascii(figure.x_label);
  cv::Size xsz = cv::getTextSize(xl, kFont, 0.55, 1, &base);
  cv::putText(img, xl, {left + (plot_area.width - xsz.width) / 2, h - 18}, kFont, 0.55, black, 1,
              cv::LINE_AA);
  const std::string yl = Ascii(figure.y_label);
  if (!yl.empty()) {
    cv::Size ysz = cv::getTextSize(yl, kFont, 0.55, 1, &base);
    cv::Mat text(ysz.height + base + 4, ysz.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
    cv::putText(text, yl, {2, ysz.height + 2}, kFont, 0.55, black, 1, cv::LINE_AA);
    cv::Mat rotated;
    cv::rotate(text, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int y0 = std::max(0, top + (plot_area.height - rotated.rows) / 2);
    const int x0 = 8;
    if (y0 + rotated.rows <= h && x0 + rotated.cols <= w) {
      rotated.copyTo(img(cv::Rect(x0, y0, rotated.cols, rotated.rows)));
    }
  }
  int ly = top + 18;
  for (size_t k = 0; k < figure.series.size(); ++k) {
    const std::string label = Ascii(figure.series[k].label);
    if (label.empty()) continue;
    const cv::Scalar color = kColors[k % std::size(kColors)];
    cv::Size lsz = cv::getTextSize(label, kFont, 0.45, 1, &base);
    const int x1 = left + plot_area.width - 12 - lsz.width;
    cv::line(img, {x1 - 30, ly - 4}, {x1 - 6, ly - 4}, color, 2, cv::LINE_AA);
    cv::putText(img, label, {x1, ly}, kFont, 0.45, black, 1, cv::LINE_AA);
    ly += 18;
  }

  AtomicFile out(path);
  std::vector<uchar> png;
  if (!cv::imencode(".png", img, png)) {
    throw IoError(fmt::format("plot: {}: PNG encoding failed", path.string()));
  }
  {
    std::FILE* f = std::fopen(out.temp_path().c_str(), "wb");
    if (!f) throw IoError(fmt::format("plot: {}: cannot write", path.string()));
    const size_t n = std::fwrite(png.data(), 1, png.size(), f);
    const bool ok = std::fclose(f) == 0 && n == png.size();
    if (!ok) throw IoError(fmt::format("plot: {}: write failed", path.string()));
  }
  out.Commit();
}

}  // namespace ct2dem::plot
