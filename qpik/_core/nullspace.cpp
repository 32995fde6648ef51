// The compiled twin of qpik/nullspace.py; see nullspace.hpp.
#include "nullspace.hpp"

namespace qpik {

double damping_for(double sigma_min, double damping, double threshold) {
  if (sigma_min >= threshold) return 0.0;
  const double ratio = sigma_min / threshold;
  return damping * damping * (1.0 - ratio * ratio);
}

void ClosedForms::damped(const std::vector<WeightedLevel>& levels, Vec& x) {
  x = Vec::Zero(n_);
  Z_ = Z0_;
  const std::size_t last = levels.size() - 1;
  for (std::size_t k = 0; k < levels.size(); ++k) {
    const auto& L = levels[k];
    A_.noalias() = L.J * Z_;
    // The fast path also proves σ_min >= threshold, where the damping is zero.
    alg_.compute(A_, rank_tol_, threshold_);
    if (alg_.rank()) {
      const double lam2 =
          tikhonov_ + (alg_.fast() ? 0.0 : damping_for(alg_.sigma_min_kept(), damping_,
                                                       threshold_));
      r_ = L.p;
      r_.noalias() -= L.J * x;
      c_.resize(Z_.cols());
      alg_.pinv_apply(r_, lam2, c_);
      x.noalias() += Z_ * c_;
    }
    if (k < last) {
      alg_.null_basis(Q_);
      Zn_.noalias() = Z_ * Q_;
      Z_.swap(Zn_);
      if (Z_.cols() == 0) break;  // nothing left for the lower levels
    }
  }
}

void ClosedForms::exact(const std::vector<WeightedLevel>& levels, bool hard0,
                        LevelSolver& ls, Vec& x) {
  x = Vec::Zero(n_);
  Z_ = Z0_;
  for (std::size_t k = 0; k < levels.size(); ++k) {
    const auto& L = levels[k];
    if (k == 0 && hard0) {
      A_.noalias() = L.J * Z_;
      alg_.compute(A_, rank_tol_);
      c_.resize(Z_.cols());
      alg_.pinv_apply(L.p, 0.0, c_);
      x.noalias() = Z_ * c_;
      alg_.null_basis(Q_);
      Zn_.noalias() = Z_ * Q_;
      Z_.swap(Zn_);
    } else {
      ls.unconstrained(L.J, L.p, x, Z_, xn_, Zn_);
      x.swap(xn_);
      Z_.swap(Zn_);
    }
    if (Z_.cols() == 0) break;
  }
  if (Z_.cols() && ls_tie_break_needed(levels.size(), hard0)) {
    c_.noalias() = Z_.transpose() * (ls.Wm() * x);
    x.noalias() -= Z_ * c_;
  }
}

}  // namespace qpik
