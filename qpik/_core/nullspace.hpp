// The compiled twin of qpik/nullspace.py: the recursive closed form of strict
// priorities, qdot = J₁⁺ṗ₁ + N₁(J₂N₁)⁺(ṗ₂ − J₂J₁⁺ṗ₁) + ... (eqs. 3-39..3-50), no bounds.
#pragma once

#include <memory>
#include <vector>

#include "subspace.hpp"

namespace qpik {

// One level as the hierarchy hands it over: row-weighted J and ṗ.
struct WeightedLevel {
  Mat J;
  Vec p;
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
  ClosedForms(int n, std::size_t n_levels, const Mat& Z0, double rank_tol, double damping,
              double threshold, double tikhonov, bool z0_diag);
  // The null-space method: adaptive damping of every level's smallest σ.
  void damped(const std::vector<WeightedLevel>& levels, Vec& x);
  // The cascade's answer when no bound is active (its optimality certificate), with the
  // cascade's own per-level solvers.
  void exact(const std::vector<WeightedLevel>& levels, bool hard0,
             std::vector<std::unique_ptr<LevelSolver>>& ls, Vec& x);

 private:
  struct Work {
    LevelAlgebra alg;
    Mat A, Q;
    Vec r, c;
  };
  int n_;
  double rank_tol_, damping_, threshold_, tikhonov_;
  bool z0_diag_;
  std::vector<Work> work_;
  std::vector<Mat> Z_;  // Z_[k]: what the levels above k leave free (Z_[0] = Z₀)
  Vec xn_, Wx_, g_;
};

}  // namespace qpik
