#pragma once
/// @file Contact and parallel-bond laws of the DEM engine, with their equations and references.
///
/// Sign conventions (used everywhere in dem/):
///   - For a pair (i, j) the unit normal n points from ball i to ball j; the overlap is
///     δ = r_i + r_j − |x_j − x_i| (> 0 in contact).
///   - The relative velocity at the contact point c is v_rel = (v_j + ω_j × (c − x_j)) −
///     (v_i + ω_i × (c − x_i)); its normal part v_n = v_rel·n is > 0 when the balls separate, and
///     its shear part is v_s = v_rel − v_n n.
///   - Forces and moments stored for a pair act on ball j; ball i gets the opposite.
///
/// Contact laws (ball–ball; a wall is a ball of infinite radius and mass):
///
///   Linear (PFC "linear" model, Itasca PFC 5 manual, linear model with the deformability
///   method): k_n = E*·A/L with A = π·min(r_i, r_j)², L = r_i + r_j (L = r for a wall),
///   k_s = k_n/κ* (κ* = normal-to-shear stiffness ratio). F_n = k_n δ.
///
///   Hertz–Mindlin (no-slip Mindlin; Johnson, Contact Mechanics 1985, §4.2 and §7.2; as in
///   Di Renzo & Di Maio, Chem. Eng. Sci. 59, 2004): R* = r_i r_j/(r_i + r_j) (= r for a wall),
///   E*⁻¹ = 2(1 − ν²)/E (equal materials; (1 − ν²)/E against a rigid wall),
///   G* ⁻¹ = 2(2 − ν)/G with G = E/(2(1 + ν)) (equal materials; (2 − ν)/G for a rigid wall),
///   F_n = (4/3) E* √R* δ^{3/2}, tangent normal stiffness S_n = 2 E* √(R* δ), tangential stiffness
///   k_t = 8 G* √(R* δ).
///
///   Shear force (both models): incremental, F_s ← P(F_s) − k_s v_s Δt, where P rotates the old
///   force into the current tangent plane keeping its magnitude; Coulomb limit |F_s| ≤ μ F_n^e
///   (F_n^e the elastic normal force); when sliding, F_s is scaled back to μ F_n^e and the shear
///   dashpot is off (as PFC).
///
///   Viscous damping from a restitution coefficient e: β = −ln e / √(ln² e + π²).
///   Linear: c_n = 2β √(m* k_n), c_s = 2β √(m* k_s) (exact restitution e for a linear
///   spring–dashpot whose force may become tensile near separation; Itasca PFC 5 "dashpot, full
///   normal mode"). Hertz: F_d = −c δ^{1/4} v (Tsuji, Tanaka & Ishida, Powder Technol. 71, 1992),
///   c_n = α √(m* K_h), K_h = (4/3) E* √R*, where α(e) is obtained at set-up by integrating the
///   dimensionless impact ODE x'' = −x^{3/2} − α x^{1/4} x' and inverting e(α) by bisection, so the
///   restitution equals e exactly (independent of impact speed); the shear dashpot uses the same
///   α on the current k_t: c_s = α √(m* k_t) · √(2/3) (the Tsuji scaling with S_t).
///   m* = m_i m_j/(m_i + m_j) (= m for a wall).
///
///   Local (non-viscous) damping (PFC; Cundall, 1987): every force and moment component on a
///   ball gets F_d = −α_l |F| sign(v), α_l = local_damping (0.7 typical for quasi-static tests).
///
/// Parallel bond (Potyondy & Cundall, Int. J. Rock Mech. Min. Sci. 41, 2004, eqs. 4–11):
///   R̄ = λ min(r_i, r_j) (or as given in agglomerates.h5), Ā = π R̄², Ī = π R̄⁴/4, J̄ = π R̄⁴/2;
///   k̄_n = Ē/L (stiffness per area, Pa/m) with L = r_i + r_j, k̄_s = k̄_n/κ̄.
///   Increments per step (Δθ = (ω_j − ω_i) Δt, Δθ_t = Δθ·n, Δθ_b = Δθ − Δθ_t n):
///     ΔF̄_n = k̄_n Ā v_n Δt                 (F̄_n > 0 is TENSION here; the paper's F̄_n is −F̄_n)
///     ΔF̄_s = −k̄_s Ā v_s Δt                 (vector in the contact plane; force on ball j)
///     ΔM̄_t = −k̄_s J̄ Δθ_t                   (twisting moment, scalar along n)
///     ΔM̄_b = −k̄_n Ī Δθ_b                   (bending moment, vector in the contact plane)
///   The force on ball j is −F̄_n n + F̄_s (tension pulls j back towards i), the moment on j is
///   M̄_t n + M̄_b, plus the moment of the force about each ball centre.
///   Failure (tension positive):
///     σ_max = F̄_n/Ā + |M̄_b| R̄/Ī ≥ σ̄_c  → broken in tension
///     τ_max = |F̄_s|/Ā + |M̄_t| R̄/J̄ ≥ τ̄_c → broken in shear
///   (tension is checked first). A broken bond carries no force; the pair keeps the ordinary
///   frictional contact law, which acts in parallel with intact bonds as in the paper.

#include <cmath>

namespace ct2dem::dem {

/// The ball–ball and ball–wall contact law.
enum class ContactModel { kLinear, kHertzMindlin };

/// β of a linear spring–dashpot with restitution e (0 < e ≤ 1): −ln e / √(ln² e + π²).
inline double LinearDampingRatio(double restitution) {
  if (restitution >= 1) return 0;
  const double l = std::log(restitution);
  return -l / std::sqrt(l * l + M_PI * M_PI);
}

/// α of the Tsuji Hertz dashpot F = −α √(m* K_h) δ^{1/4} δ̇ that gives restitution e
/// (0 < e ≤ 1), by integrating the dimensionless impact and bisecting (accurate to 1e-7 in e).
double HertzDampingAlpha(double restitution);

/// Restitution of the Tsuji Hertz dashpot with dimensionless coefficient α (the inverse of
/// HertzDampingAlpha), by RK4 on x'' = −x^{3/2} − α x^{1/4} x', x(0) = 0, x'(0) = 1.
double HertzRestitution(double alpha);

}  // namespace ct2dem::dem
