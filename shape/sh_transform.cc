#include "shape/sh_transform.h"

#include <fftw3.h>
#include <fmt/format.h>

#include <Eigen/Dense>
#include <cmath>
#include <complex>
#include <mutex>
#include <numbers>

#include "core/error.h"
#include "core/sh_basis.h"

namespace ct2dem::shape {
namespace {

// FFTW's planner is not thread-safe; execution with new arrays is.
std::mutex& PlannerMutex() {
  static std::mutex m;
  return m;
}

struct FftwFree {
  void operator()(void* p) const { fftw_free(p); }
};
using RealBuffer = std::unique_ptr<double[], FftwFree>;
using ComplexBuffer = std::unique_ptr<fftw_complex[], FftwFree>;

RealBuffer AllocReal(size_t n) { return RealBuffer(fftw_alloc_real(n)); }
ComplexBuffer AllocComplex(size_t n) { return ComplexBuffer(fftw_alloc_complex(n)); }

}  // namespace

struct ShTransform::Plans {
  fftw_plan r2c = nullptr;
  fftw_plan c2r = nullptr;
  ~Plans() {
    std::lock_guard lock(PlannerMutex());
    if (r2c) fftw_destroy_plan(r2c);
    if (c2r) fftw_destroy_plan(c2r);
  }
};

ShTransform::ShTransform(int degree, int n_theta, bool with_second_derivatives)
    : degree_(degree), second_(with_second_derivatives) {
  if (degree < 0) throw InvalidArgument(fmt::format("shape: SH degree {} is negative", degree));
  if (n_theta == 0) n_theta = degree + 1;
  if (n_theta < degree + 1) {
    throw InvalidArgument(fmt::format("shape: {} rings cannot resolve SH degree {} (need ≥ {})",
                                      n_theta, degree, degree + 1));
  }
  n_theta_ = n_theta;
  n_phi_ = 2 * n_theta;
  std::vector<double> x;
  sh::GaussLegendre(n_theta_, x, weight_);
  theta_.resize(x.size());
  const size_t nl = static_cast<size_t>(sh::LegendreCount(degree_));
  p_.resize(nl * x.size());
  dp_.resize(nl * x.size());
  if (second_) ddp_.resize(nl * x.size());
  for (size_t i = 0; i < x.size(); ++i) {
    theta_[i] = std::acos(x[i]);
    std::span<double> p(p_.data() + i * nl, nl), dp(dp_.data() + i * nl, nl);
    sh::NormalizedLegendre(degree_, theta_[i], p, dp);
    if (second_) {
      // Associated Legendre equation in θ: ŷ'' = −cot θ ŷ' − (l(l+1) − m²/sin²θ) ŷ.
      const double s = std::sin(theta_[i]), c = std::cos(theta_[i]);
      for (int l = 0; l <= degree_; ++l) {
        for (int m = 0; m <= l; ++m) {
          const size_t k = static_cast<size_t>(sh::LegendreIndex(l, m));
          ddp_[i * nl + k] = -c / s * dp[k] - (l * (l + 1.0) - m * m / (s * s)) * p[k];
        }
      }
    }
  }
  plans_ = std::make_unique<Plans>();
  const int n = n_phi_, nc = n_phi_ / 2 + 1;
  RealBuffer in = AllocReal(size());
  ComplexBuffer out = AllocComplex(static_cast<size_t>(nc) * static_cast<size_t>(n_theta_));
  std::lock_guard lock(PlannerMutex());
  plans_->r2c = fftw_plan_many_dft_r2c(1, &n, n_theta_, in.get(), nullptr, 1, n, out.get(), nullptr,
                                       1, nc, FFTW_ESTIMATE);
  plans_->c2r = fftw_plan_many_dft_c2r(1, &n, n_theta_, out.get(), nullptr, 1, nc, in.get(),
                                       nullptr, 1, n, FFTW_ESTIMATE);
  if (!plans_->r2c || !plans_->c2r) throw Error("shape: FFTW could not create a plan");
}

ShTransform::~ShTransform() = default;

double ShTransform::phi(int j) const { return 2.0 * std::numbers::pi * j / n_phi_; }

std::vector<double> ShTransform::Analyze(std::span<const double> samples) const {
  if (samples.size() != size()) {
    throw InvalidArgument(
        fmt::format("shape: {} samples for a grid of {} points", samples.size(), size()));
  }
  const size_t nc = static_cast<size_t>(n_phi_ / 2 + 1);
  RealBuffer in = AllocReal(size());
  ComplexBuffer out = AllocComplex(nc * static_cast<size_t>(n_theta_));
  std::copy(samples.begin(), samples.end(), in.get());
  fftw_execute_dft_r2c(plans_->r2c, in.get(), out.get());
  // X_m = Σ_j r_j e^{−2πi jm/n} = (n/2)(a_m − i b_m) for r = Σ a_m cos mφ + b_m sin mφ, so
  // ∫ r cos mφ dφ = (2π/n) Re X_m and ∫ r sin mφ dφ = −(2π/n) Im X_m.
  const double dphi = 2.0 * std::numbers::pi / n_phi_;
  const size_t nl = static_cast<size_t>(sh::LegendreCount(degree_));
  std::vector<double> c(static_cast<size_t>(sh::CoefficientCount(degree_)), 0.0);
  for (int i = 0; i < n_theta_; ++i) {
    const fftw_complex* ring = out.get() + static_cast<size_t>(i) * nc;
    const double* p = p_.data() + static_cast<size_t>(i) * nl;
    const double w = weight_[static_cast<size_t>(i)] * dphi;
    for (int m = 0; m <= degree_; ++m) {
      const double re = ring[m][0] * w, im = ring[m][1] * w;
      if (m == 0) {
        for (int l = 0; l <= degree_; ++l) {
          c[static_cast<size_t>(sh::Index(l, 0))] += re * p[sh::LegendreIndex(l, 0)];
        }
      } else {
        const double a = std::numbers::sqrt2 * re, b = -std::numbers::sqrt2 * im;
        for (int l = m; l <= degree_; ++l) {
          const double y = p[sh::LegendreIndex(l, m)];
          c[static_cast<size_t>(sh::Index(l, m))] += a * y;
          c[static_cast<size_t>(sh::Index(l, -m))] += b * y;
        }
      }
    }
  }
  return c;
}

namespace {

// Fills the half spectrum of every ring from per-ring Fourier coefficients (a_m, b_m) of
// r = Σ a_m cos mφ + b_m sin mφ: X_0 = a_0, X_m = (a_m − i b_m)/2, the rest zero, so that
// FFTW's unnormalised c2r returns r_j.
void FillSpectrum(fftw_complex* x, const std::vector<double>& a, const std::vector<double>& b,
                  int degree, size_t nc) {
  for (size_t k = 0; k < nc; ++k) x[k][0] = x[k][1] = 0.0;
  x[0][0] = a[0];
  for (int m = 1; m <= degree; ++m) {
    x[m][0] = 0.5 * a[static_cast<size_t>(m)];
    x[m][1] = -0.5 * b[static_cast<size_t>(m)];
  }
}

}  // namespace

std::vector<double> ShTransform::Synthesize(std::span<const double> coefficients) const {
  const int deg = static_cast<int>(std::lround(std::sqrt(coefficients.size()))) - 1;
  if (deg > degree_ || static_cast<size_t>(sh::CoefficientCount(deg)) != coefficients.size()) {
    throw InvalidArgument(fmt::format("shape: {} coefficients do not fit a transform of degree {}",
                                      coefficients.size(), degree_));
  }
  const size_t nc = static_cast<size_t>(n_phi_ / 2 + 1);
  const size_t nl = static_cast<size_t>(sh::LegendreCount(degree_));
  ComplexBuffer spec = AllocComplex(nc * static_cast<size_t>(n_theta_));
  RealBuffer out = AllocReal(size());
  std::vector<double> a(static_cast<size_t>(deg) + 1), b(a.size());
  for (int i = 0; i < n_theta_; ++i) {
    const double* p = p_.data() + static_cast<size_t>(i) * nl;
    for (int m = 0; m <= deg; ++m) {
      double am = 0, bm = 0;
      for (int l = m; l <= deg; ++l) {
        const double y = p[sh::LegendreIndex(l, m)];
        am += coefficients[static_cast<size_t>(sh::Index(l, m))] * y;
        if (m > 0) bm += coefficients[static_cast<size_t>(sh::Index(l, -m))] * y;
      }
      const double f_m = m == 0 ? 1.0 : std::numbers::sqrt2;
      a[static_cast<size_t>(m)] = f_m * am;
      b[static_cast<size_t>(m)] = f_m * bm;
    }
    FillSpectrum(spec.get() + static_cast<size_t>(i) * nc, a, b, deg, nc);
  }
  fftw_execute_dft_c2r(plans_->c2r, spec.get(), out.get());
  return std::vector<double>(out.get(), out.get() + size());
}

GridFields ShTransform::SynthesizeFields(std::span<const double> coefficients) const {
  if (!second_) throw Error("shape: SynthesizeFields needs a transform with second derivatives");
  const int deg = static_cast<int>(std::lround(std::sqrt(coefficients.size()))) - 1;
  if (deg > degree_ || static_cast<size_t>(sh::CoefficientCount(deg)) != coefficients.size()) {
    throw InvalidArgument(fmt::format("shape: {} coefficients do not fit a transform of degree {}",
                                      coefficients.size(), degree_));
  }
  const size_t nc = static_cast<size_t>(n_phi_ / 2 + 1);
  const size_t nl = static_cast<size_t>(sh::LegendreCount(degree_));
  const size_t nr = static_cast<size_t>(n_theta_);
  // Six fields: 0 r, 1 r_θ, 2 r_θθ (from ŷ, ŷ', ŷ''), 3 r_φ, 4 r_φφ, 5 r_θφ (φ derivatives of
  // the first three: cos → −m sin, sin → m cos).
  std::array<ComplexBuffer, 6> spec;
  for (auto& s : spec) s = AllocComplex(nc * nr);
  const size_t na = static_cast<size_t>(deg) + 1;
  std::array<std::vector<double>, 6> a, b;
  for (int k = 0; k < 6; ++k) {
    a[static_cast<size_t>(k)].assign(na, 0.0);
    b[static_cast<size_t>(k)].assign(na, 0.0);
  }
  for (size_t i = 0; i < nr; ++i) {
    const double* p = p_.data() + i * nl;
    const double* dp = dp_.data() + i * nl;
    const double* ddp = ddp_.data() + i * nl;
    for (int m = 0; m <= deg; ++m) {
      double s[3][2] = {{0, 0}, {0, 0}, {0, 0}};
      for (int l = m; l <= deg; ++l) {
        const int k = sh::LegendreIndex(l, m);
        const double ca = coefficients[static_cast<size_t>(sh::Index(l, m))];
        const double cb = m > 0 ? coefficients[static_cast<size_t>(sh::Index(l, -m))] : 0.0;
        s[0][0] += ca * p[k];
        s[0][1] += cb * p[k];
        s[1][0] += ca * dp[k];
        s[1][1] += cb * dp[k];
        s[2][0] += ca * ddp[k];
        s[2][1] += cb * ddp[k];
      }
      const double f_m = m == 0 ? 1.0 : std::numbers::sqrt2;
      const size_t mm = static_cast<size_t>(m);
      for (int k = 0; k < 3; ++k) {
        a[static_cast<size_t>(k)][mm] = f_m * s[k][0];
        b[static_cast<size_t>(k)][mm] = f_m * s[k][1];
      }
      // ∂φ of a cos + b sin = m b cos − m a sin; ∂φφ = −m² (a cos + b sin).
      a[3][mm] = m * b[0][mm];
      b[3][mm] = -m * a[0][mm];
      a[4][mm] = -static_cast<double>(m) * m * a[0][mm];
      b[4][mm] = -static_cast<double>(m) * m * b[0][mm];
      a[5][mm] = m * b[1][mm];
      b[5][mm] = -m * a[1][mm];
    }
    for (size_t k = 0; k < 6; ++k) FillSpectrum(spec[k].get() + i * nc, a[k], b[k], deg, nc);
  }
  GridFields f;
  std::array<std::vector<double>*, 6> dst = {&f.r, &f.r_t, &f.r_tt, &f.r_p, &f.r_pp, &f.r_tp};
  RealBuffer out = AllocReal(size());
  for (size_t k = 0; k < 6; ++k) {
    fftw_execute_dft_c2r(plans_->c2r, spec[k].get(), out.get());
    dst[k]->assign(out.get(), out.get() + size());
  }
  return f;
}

double ShTransform::WeightedRms(std::span<const double> values) const {
  double sum = 0;
  for (int i = 0; i < n_theta_; ++i) {
    double ring = 0;
    for (int j = 0; j < n_phi_; ++j) {
      const double v =
          values[static_cast<size_t>(i) * static_cast<size_t>(n_phi_) + static_cast<size_t>(j)];
      ring += v * v;
    }
    sum += weight_[static_cast<size_t>(i)] * ring;
  }
  // Σ w_i = 2 and Δφ = 2π/n_φ: the total weight is 4π.
  return std::sqrt(sum * (2.0 * std::numbers::pi / n_phi_) / (4.0 * std::numbers::pi));
}

std::vector<double> FitLeastSquares(int degree, std::span<const double> theta,
                                    std::span<const double> phi, std::span<const double> r,
                                    double lambda) {
  const size_t n = r.size();
  const int nc = sh::CoefficientCount(degree);
  if (theta.size() != n || phi.size() != n) {
    throw InvalidArgument(fmt::format("shape: least squares got {} θ, {} φ and {} r values",
                                      theta.size(), phi.size(), n));
  }
  if (lambda < 0 || !std::isfinite(lambda)) {
    throw InvalidArgument(fmt::format("shape: regularisation λ = {} must be ≥ 0", lambda));
  }
  if (lambda == 0 && n < static_cast<size_t>(nc)) {
    throw InvalidArgument(fmt::format(
        "shape: {} points cannot determine {} SH coefficients of degree {} without regularisation",
        n, nc, degree));
  }
  // Normal equations accumulated row by row: memory O(nc²), not O(N nc).
  Eigen::MatrixXd ata = Eigen::MatrixXd::Zero(nc, nc);
  Eigen::VectorXd atb = Eigen::VectorXd::Zero(nc);
  Eigen::VectorXd y(nc);
  constexpr size_t kBlock = 256;
  Eigen::MatrixXd block(kBlock, nc);
  Eigen::VectorXd rb(kBlock);
  for (size_t start = 0; start < n; start += kBlock) {
    const size_t count = std::min(kBlock, n - start);
    for (size_t k = 0; k < count; ++k) {
      sh::EvaluateBasis(degree, theta[start + k], phi[start + k],
                        std::span<double>(y.data(), static_cast<size_t>(nc)));
      block.row(static_cast<Eigen::Index>(k)) = y.transpose();
      rb(static_cast<Eigen::Index>(k)) = r[start + k];
    }
    const auto rows = block.topRows(static_cast<Eigen::Index>(count));
    ata.selfadjointView<Eigen::Lower>().rankUpdate(rows.transpose());
    atb.noalias() += rows.transpose() * rb.head(static_cast<Eigen::Index>(count));
  }
  const double scale = lambda * static_cast<double>(n) / (4.0 * std::numbers::pi);
  for (int l = 0; l <= degree; ++l) {
    const double pen = scale * std::pow(l * (l + 1.0), 2);
    for (int m = -l; m <= l; ++m) ata(sh::Index(l, m), sh::Index(l, m)) += pen;
  }
  // LDLT reads only the lower triangle, which is what rankUpdate filled.
  Eigen::LDLT<Eigen::MatrixXd, Eigen::Lower> ldlt(ata);
  if (ldlt.info() != Eigen::Success) {
    throw NumericalError("shape: least-squares normal equations are singular");
  }
  Eigen::VectorXd c = ldlt.solve(atb);
  if (!c.allFinite()) throw NumericalError("shape: least-squares solution is not finite");
  return std::vector<double>(c.data(), c.data() + nc);
}

}  // namespace ct2dem::shape
