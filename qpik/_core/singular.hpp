// The compiled twin of qpik/singular.py: step-consistent damping of near-singular
// directions (eq. 3-38). See that module for the derivation; the constants and formulas
// here are the same.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Dense>

namespace qpik {

constexpr double SIGMA0_RATIO = 2.0;  // σ₀ = SIGMA0_RATIO·λ₀: the damping band's edge
constexpr double STOP_RATIO = 1e-6;   // σ_stop = STOP_RATIO·‖A‖_F
constexpr double FREEZE_RATIO = 4.0;  // σ_f = FREEZE_RATIO·h·‖r‖ of freeze()
constexpr double ROW_TOL = 1e-9;      // a shorter row of Z: a joint fixed above (bound_gap)
constexpr double GAMMA_SKIP = 1e-12;  // γ below: the step is dropped, its QP not solved

// The smallest σ that a level must provably exceed for the filter not to act: every
// σᵢ >= max(σ₀, 2σ_stop) (σ₀² = SIGMA0_RATIO²·h·‖r‖). Returns (σ₀, 2·STOP_RATIO), the
// absolute and the ‖A‖_F-relative part; both zero when the filter is off.
struct FilterFloor {
  double absolute = 0.0, relative = 0.0;
};
inline FilterFloor filter_floor(double h, double request_norm) {
  if (!(h > 0.0) || !(request_norm > 0.0)) return {};
  return {SIGMA0_RATIO * std::sqrt(h * request_norm), 2.0 * STOP_RATIO};
}


// ramp(σ) = clip(σ/σ_stop − 1, 0, 1).
inline double stop_ramp(double s, double fro2) {
  const double stop = STOP_RATIO * std::sqrt(fro2);
  if (!(stop > 0.0)) return 1.0;
  return std::min(std::max(s / stop - 1.0, 0.0), 1.0);
}

// Whether a level's smallest kept σ is below 2σ_stop, where the stop ramp acts (twin of
// singular.in_stop_band).
inline bool in_stop_band(double s_min, double fro2) {
  return s_min < 2.0 * STOP_RATIO * std::sqrt(fro2);
}

// The relative σ floor a least-squares level's fast paths prove: above 2σ_stop its stop
// ramp does not act, and only its curved rows' damping (CurvedDamping) is left to decide.
inline double ls_floor(double h) { return h > 0.0 ? 2.0 * STOP_RATIO : 0.0; }

// Per joint, the share min(1, room/|δ|) of a level's step δ = x_new − x̄ that the bounds
// leave it, the room measured from x̄ toward δ's side; 1 where δ = 0 (twin of
// singular.room_share).
template <class V>
void room_share(const V& x, const V& x_new, const V& lo, const V& up, V& share) {
  share.resize(x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const double delta = x_new[i] - x[i];
    if (delta == 0.0) {
      share[i] = 1.0;
      continue;
    }
    const double room = std::max(delta > 0.0 ? up[i] - x[i] : x[i] - lo[i], 0.0);
    share[i] = std::min(room / std::abs(delta), 1.0);  // inf room: 1
  }
}

// gain_i = ramp(σᵢ)·σᵢ/(σᵢ² + lam2): a least-squares level's step in the stop band.
template <class S, class G>
void ramped_gain(const S& s, double lam2, double fro2, G& gain) {
  gain.resize(s.size());
  for (Eigen::Index i = 0; i < s.size(); ++i)
    gain[i] = stop_ramp(s[i], fro2) * s[i] / (s[i] * s[i] + lam2);
}

// Per singular direction, the step per unit of request ramp(σᵢ)·σᵢ/(σᵢ² + base + λᵢ²)
// into `gain`; false when the filter does not act (twin of singular.request_gain).
template <class S, class G>
bool request_gain(const S& s, double request_norm, double h, double fro2, double base,
                  G& gain) {
  const auto k = s.size();
  if (!(h > 0.0) || !(request_norm > 0.0) || k == 0) return false;
  const double lam0_sq = h * request_norm;
  const double sigma0_sq = SIGMA0_RATIO * SIGMA0_RATIO * lam0_sq;
  const double stop = STOP_RATIO * std::sqrt(fro2);
  const double last = s[k - 1];
  if (last * last >= sigma0_sq && last >= 2.0 * stop) return false;
  gain.resize(k);
  for (Eigen::Index i = 0; i < k; ++i) {
    const double si = s[i];
    const double lam2 = lam0_sq * std::max(1.0 - si * si / sigma0_sq, 0.0);
    const double ramp = stop > 0.0 ? std::min(std::max(si / stop - 1.0, 0.0), 1.0) : 1.0;
    const double denom = si * si + base + lam2;
    gain[i] = denom > 0.0 ? ramp * si / denom : 0.0;
  }
  return true;
}

// γ = min(1, (σ/2σ_f)²) (twin of singular.freeze).
inline double freeze(double sigma_gap, double request_norm, double h) {
  if (!(h > 0.0) || !(request_norm > 0.0) || !std::isfinite(sigma_gap)) return 1.0;
  const double edge = 2.0 * FREEZE_RATIO * h * request_norm;
  if (sigma_gap >= edge) return 1.0;
  const double ratio = sigma_gap / edge;
  return ratio * ratio;
}

}  // namespace qpik
