// The compiled twin of qpik/nullspace.py; see nullspace.hpp.
#include "nullspace.hpp"

namespace qpik {

double damping_for(double sigma_min, double damping, double threshold) {
  if (sigma_min >= threshold) return 0.0;
  const double ratio = sigma_min / threshold;
  return damping * damping * (1.0 - ratio * ratio);
}

ClosedForms::ClosedForms(int n, std::size_t n_levels, const Mat& Z0, double rank_tol,
                         double damping, double threshold, double tikhonov, bool z0_diag)
    : n_(n), rank_tol_(rank_tol), damping_(damping), threshold_(threshold),
      tikhonov_(tikhonov), z0_diag_(z0_diag), work_(n_levels), Z_(n_levels + 1) {
  Z_[0] = Z0;
}

void ClosedForms::damped(const std::vector<WeightedLevel>& levels, Vec& x) {
  x.setZero(n_);
  const std::size_t last = levels.size() - 1;
  for (std::size_t k = 0; k < levels.size(); ++k) {
    const auto& L = levels[k];
    auto& w = work_[k];
    const Mat& Z = Z_[k];
    const bool diag = k == 0 && z0_diag_;
    mul_right(L.J, Z, diag, w.A);
    // The fast path also proves σ_min >= threshold, where the damping is zero.
    w.alg.compute(w.A, rank_tol_, threshold_);
    if (w.alg.rank()) {
      const double lam2 =
          tikhonov_ +
          (w.alg.fast() ? 0.0 : damping_for(w.alg.sigma_min_kept(), damping_, threshold_));
      w.r = L.p;
      w.r.noalias() -= L.J * x;
      w.c.resize(Z.cols());
      w.alg.pinv_apply(w.r, lam2, w.c);
      add_mul(Z, w.c, diag, x);
    }
    if (k < last) {
      w.alg.null_basis(w.Q);
      mul_left(Z, w.Q, diag, Z_[k + 1]);
      if (Z_[k + 1].cols() == 0) break;  // nothing left for the lower levels
    }
  }
}

void ClosedForms::exact(const std::vector<WeightedLevel>& levels, bool hard0,
                        std::vector<std::unique_ptr<LevelSolver>>& ls, Vec& x) {
  x.setZero(n_);
  std::size_t k = 0;
  for (; k < levels.size(); ++k) {
    const auto& L = levels[k];
    const Mat& Z = Z_[k];
    const bool diag = k == 0 && z0_diag_;
    if (k == 0 && hard0) {
      auto& w = work_[0];
      mul_right(L.J, Z, diag, w.A);
      w.alg.compute(w.A, rank_tol_);
      w.c.resize(Z.cols());
      w.alg.pinv_apply(L.p, 0.0, w.c);
      x.setZero(n_);
      add_mul(Z, w.c, diag, x);
      w.alg.null_basis(w.Q);
      mul_left(Z, w.Q, diag, Z_[1]);
    } else {
      ls[k]->unconstrained(L.J, L.p, x, Z, xn_, Z_[k + 1], diag);
      x.swap(xn_);
    }
    if (Z_[k + 1].cols() == 0) break;
  }
  const Mat& Zlast = Z_[std::min(k + 1, levels.size())];
  if (Zlast.cols() && ls_tie_break_needed(levels.size(), hard0)) {
    Wx_.noalias() = ls[0]->Wm() * x;
    g_.noalias() = Zlast.transpose() * Wx_;
    x.noalias() -= Zlast * g_;
  }
}

}  // namespace qpik
