// The compiled twin of qpik/nullspace.py: the recursive closed form of strict
// priorities, qdot = J₁⁺ṗ₁ + N₁(J₂N₁)⁺(ṗ₂ − J₂J₁⁺ṗ₁) + ... (eqs. 3-39..3-50), no bounds.
#pragma once

#include <memory>
#include <vector>

#include "subspace.hpp"

namespace qpik {

// One level as the hierarchy hands it over: row-weighted J and ṗ, and the rows whose
// step damping acts (CurvedDamping: nullptr, every row) with their largest weight.
struct WeightedLevel {
  Mat J;
  Vec p;
  const std::vector<int>* curved = nullptr;
  double omega = 1.0;
};

// λ² of the damped inverse (twin of qpik.inverse.damping_for with adaptive=True).
double damping_for(double sigma_min, double damping, double threshold);

// A least-squares level leaves its null part to the levels below; after the last one
// the W-norm decides it (a single hard level has minimised the W-norm itself).
inline bool ls_tie_break_needed(std::size_t n_levels, bool hard0) {
  return !(n_levels == 1 && hard0);
}

class ClosedForms {
 public:
  // step_damping: the h of singular.hpp.
  ClosedForms(int n, std::size_t n_levels, const Mat& Z0, double rank_tol, double damping,
              double threshold, double tikhonov, bool z0_diag, double step_damping = 0.0);
  // The null-space method: adaptive damping of every level's smallest σ, and the step
  // damping of singular.hpp.
  void damped(const std::vector<WeightedLevel>& levels, bool hard0, Vec& x);
  // The cascade's answer when no bound is active (its optimality certificate), with the
  // cascade's own per-level solvers.
  // The bounds enter only through the freeze of the lower levels (singular.hpp), as in
  // the cascade.
  void exact(const std::vector<WeightedLevel>& levels, bool hard0,
             std::vector<std::unique_ptr<LevelSolver>>& ls, const Vec& lo, const Vec& up,
             Vec& x);
  // Z₀ replaced between steps (Hierarchy::set_weight).
  void set_weight(const Mat& Z0, bool z0_diag) {
    Z_[0] = Z0;
    z0_diag_ = z0_diag;
  }
  // After either: whether the step damping acted on level k.
  bool level_damped(std::size_t k) const { return damped_[k] != 0; }

 private:
  struct Work {
    LevelAlgebra alg;
    CurvedDamping curved;
    Mat A, Q;
    Vec r, c;
  };
  int n_;
  double rank_tol_, damping_, threshold_, tikhonov_, h_;
  bool z0_diag_;
  Gaps gaps_;
  BoundGap bound_gap_;
  std::vector<char> damped_;
  Vec gain_;
  std::vector<Work> work_;
  std::vector<Mat> Z_;  // Z_[k]: what the levels above k leave free (Z_[0] = Z₀)
  Vec xn_, Wx_, g_;
};

}  // namespace qpik
