#pragma once
/// @file Ring artefacts of µCT slices: detection and correction.
///
/// A miscalibrated detector pixel adds the same offset to every point at one distance from the
/// rotation axis: a ring in every reconstructed slice. The correction is the polar-coordinate
/// method of Sijbers & Postnov, "Reduction of ring artefacts in high resolution micro-CT
/// reconstructions", Phys. Med. Biol. 49 (2004) N247–N253 (as in tomopy's remove_ring), in our
/// own implementation: each slice is resampled on a polar grid about the rotation centre (1 px
/// radial step, 2⌈πR⌉ angles, bilinear), a median along the radius over `window` pixels removes
/// the rings but keeps the structure (a median keeps steps and features wider than half its
/// window), the median along the angle of the difference image − radial median is the ring
/// profile p(r) (structure residuals have a random sign along the angle, a ring does not), and
/// p(ρ) is subtracted from every pixel at radius ρ (linear between radii). The slow part of the
/// rings (what the radial median follows: clusters of adjacent rings as wide as half the
/// window) stays, as in every method of this family, hence the longer window for strong rings
/// (kStrongRingWindow). Within half a window of the field of view's edge the window shrinks to
/// the largest complete one centred on the radius.
///
/// Detection: the ring strength of a volume is the RMS over the valid pixels of the estimated
/// ring image p(ρ(x, y)) on a few evenly spaced slices of the input, divided by the grain/pore
/// contrast (the difference of the two Otsu class means of the same pixels). What cuts grains
/// is a ring offset comparable to half the contrast (the threshold margin), whatever the
/// noise, hence the contrast, not the noise, as the scale.

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "core/progress.h"
#include "imaging/passes.h"

namespace ct2dem::imaging {

/// Radial median length in pixels of the correction for rings under kRingResidualWarning
/// (--ring-window 0, the default, picks it or kStrongRingWindow by the measured strength).
inline constexpr double kDefaultRingWindow = 15;

/// Radial median length in pixels of the correction for rings at or above kRingResidualWarning
/// (session 7). The phantom's rings fall on 20 % of the radii at random, so strong rings come
/// with clusters of adjacent rings ~12 px wide, which a 15 px median follows (their "slow
/// part"): 256³ seed 3 kept a −0.34 × contrast band at r = 77–87 px and 87.5 % of its grains
/// matched; with 31 px (and the edge windows of RingEstimator::Profile) the band is removed and
/// 100 % match. Not for every correction: a 31 px median removes pores narrower than ~16 px, so
/// the radially layered packing of a small cylinder leaks into the profile (the 128³ ring-free
/// phantom, R/d50 ≈ 2.3, was changed by ±0.04–0.08 × contrast at some radii with --rings on, by
/// ≤ 0.013 with 15 px).
inline constexpr double kStrongRingWindow = 31;

/// Radial median length of the detector's estimate (MeasureRings), fixed, so that ring strengths
/// and the thresholds below keep their calibration whatever --ring-window is.
inline constexpr double kRingDetectionWindow = 15;

/// Ring strength (RMS ring image / contrast) from which `--rings auto` corrects and
/// `--rings off` warns. Measured on the 128³ phantom (70 grains, seed 3; 8 sample slices):
/// ring-free 0.011 / 0.017 / 0.025 at SNR 10 / 5 / 2 (the floor is the angular median's noise,
/// ∝ σ/√R, plus the structure), and the phantom's ring amplitude a gives 0.043 (a = 0.25),
/// 0.085 (0.5), 0.12–0.15 (1.0, SNR 2–5). Amplitude 1.0 cuts grains, 0.5 does not (issue 9's
/// stress bench), so 0.05 sits at twice the noisiest ring-free floor and corrects from about
/// a = 0.3 on: early, because a correction below harm costs time but no accuracy.
inline constexpr double kRingStrengthThreshold = 0.05;

/// Ring strength from which rings cut grains: with --rings off the stage stops with
/// NumericalError (unless --allow-rings), and a corrected run warns that rings this strong are
/// only partly removed. The phantom's amplitude 1.0 measures 0.12–0.16 and, uncorrected, leaves
/// 48–74 % of the 256³ grains matched; amplitude 0.5 (0.085–0.10) loses none, so 0.115 sits
/// between the two.
inline constexpr double kRingResidualWarning = 0.115;

/// The accuracy stated for rings left uncorrected below kRingResidualWarning (--rings off with a
/// strength in [kRingStrengthThreshold, kRingResidualWarning), which warns): at least this
/// fraction of the grains matched at IoU 0.8, at most kUncorrectedRingMaxOver of them cut into
/// pieces and kUncorrectedRingMaxUnder merged. The detector's value of amplitude 0.5 and 1.0
/// overlaps at SNR 2 (256³ seeds 7 and 8 of amplitude 1.0 measure 0.099 and 0.102), so rings
/// that cut a few grains can stay below the refusal: the worst of the 6 such runs of the 256³
/// stress table (bench/imaging/RESULTS.md, session 7) matched 92.5 % with 7.5 % cut and 2.8 %
/// merged; the bounds keep a margin over that (85 % against 92.5 %, 10 % against 7.5 %, 5 %
/// against 2.8 %). The ring-free bars (95 %, 5 %) hold with --rings auto, which the warning names.
inline constexpr double kUncorrectedRingMinMatched = 0.85;
inline constexpr double kUncorrectedRingMaxOver = 0.10;
inline constexpr double kUncorrectedRingMaxUnder = 0.05;

/// The rotation centre (x, y) in voxels of the (cropped) slices, from --ring-centre: "slice"
/// (the centre of the slices as read: ((nx − 1)/2, (ny − 1)/2)), "fov" (the centre of the field
/// of view `fov`; the slice centre when there is none) or "cx,cy" (pixels of the original,
/// uncropped slices, shifted by the crop `offset` (x, y, z)). Throws InvalidArgument naming
/// --ring-centre for any other text.
std::array<double, 2> RingCentre(const std::string& text, uint64_t nx, uint64_t ny,
                                 const std::array<uint64_t, 3>& offset, const FieldOfView& fov);

/// The correction's radial median length: `option` (--ring-window) if > 0, else
/// kStrongRingWindow for a measured `strength` at or above kRingResidualWarning and
/// kDefaultRingWindow below.
double RingWindowFor(double option, double strength);

/// Throws InvalidArgument naming --ring-centre unless `text` is slice, fov or cx,cy (finite).
void ValidateRingCentre(const std::string& text);

/// The polar sampling of slices of nx × ny pixels about one centre, shared by all slices of a
/// volume. Only the columns where `column_valid` [ny][nx] is non-zero (every column when empty)
/// are read or changed.
class RingEstimator {
 public:
  RingEstimator(uint64_t nx, uint64_t ny, std::array<double, 2> centre,
                std::span<const uint8_t> column_valid, double window = kDefaultRingWindow);

  /// Ring profile of one slice (nx × ny, row-major) for the correction: p[k] at radius k
  /// pixels, k < radii(); 0 at radii under 2 pixels (too few pixels for a median) and where no
  /// sample is valid. Radial median over `window`; within half a window of the edge of the
  /// valid region over the largest complete window centred on the radius (at least 5 samples;
  /// closer to the edge no correction).
  std::vector<float> Profile(const float* slice) const;
  /// The detector's profile: radial median over kRingDetectionWindow, complete windows only
  /// (rings within half that window of the edge are not measured).
  std::vector<float> DetectionProfile(const float* slice) const;
  /// Subtracts p(ρ) (linear between radii) from the valid pixels of `slice`.
  void Subtract(float* slice, std::span<const float> profile) const;
  /// Σ p(ρ)² over the valid pixels, and their number.
  std::pair<double, uint64_t> SumSquares(std::span<const float> profile) const;

  /// Sets the correction's radial median length (pixels, ≥ 3).
  void SetWindow(double window);

  size_t radii() const { return radii_; }
  /// True if pixel i (y · nx + x) of a slice is read and corrected.
  bool ValidPixel(uint64_t i) const { return valid_[i] != 0; }
  std::array<double, 2> centre() const { return centre_; }

 private:
  uint64_t nx_, ny_;
  std::array<double, 2> centre_;
  std::vector<uint8_t> valid_;  // [ny][nx]
  int half_;                    // radial median half-width of the correction, samples
  int detection_half_;          // of the detector
  std::vector<float> Estimate(const float* slice, int half, bool edge_windows) const;
  size_t radii_ = 0, angles_ = 0;
  // Polar sample (angle a, radius r) at a * radii_ + r: top-left pixel and bilinear weights;
  // base = kInvalid when any of its 4 pixels is outside the image or invalid.
  std::vector<uint64_t> base_;
  std::vector<float> fx_, fy_;
};

/// Corrects slices [z0, z1) of the volume (z, y, x on `grid`) in place, each with its own
/// profile. Slices are independent, so the result does not depend on the thread count or on
/// which other slices are corrected in the same call (slab processing relies on this).
void CorrectRings(std::span<float> volume, const Grid& grid, uint64_t z0, uint64_t z1,
                  const RingEstimator& estimator, Progress* progress = nullptr);

/// The z indices of the detector's sample slices in a volume of nz slices: min(nz, 8) slices at
/// ⌊(k + ½) nz / K⌋.
std::vector<uint64_t> RingSampleSlices(uint64_t nz);

/// The detector's measurement.
struct RingMeasure {
  double rms = 0;       ///< RMS of the ring image over the valid pixels, grey levels
  double contrast = 0;  ///< difference of the Otsu class means, grey levels
  double strength = 0;  ///< rms / contrast (0 when the contrast is 0)
};

/// Measures the ring strength from `slices` (each nx × ny, in the input's grey levels).
RingMeasure MeasureRings(const std::vector<std::vector<float>>& slices,
                         const RingEstimator& estimator);

}  // namespace ct2dem::imaging
