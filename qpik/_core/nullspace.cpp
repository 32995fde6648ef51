// The compiled twin of qpik/nullspace.py; see nullspace.hpp.
#include "nullspace.hpp"

namespace qpik {

double damping_for(double sigma_min, double damping, double threshold) {
  if (sigma_min >= threshold) return 0.0;
  const double ratio = sigma_min / threshold;
  return damping * damping * (1.0 - ratio * ratio);
}

ClosedForms::ClosedForms(int n, std::size_t n_levels, const Mat& Z0, double rank_tol,
                         double damping, double threshold, double tikhonov, bool z0_diag,
                         double step_damping)
    : n_(n), rank_tol_(rank_tol), damping_(damping), threshold_(threshold),
      tikhonov_(tikhonov), h_(tikhonov > 0 ? 0.0 : step_damping), z0_diag_(z0_diag),
      gaps_(n_levels), damped_(n_levels, 0), work_(n_levels), Z_(n_levels + 1) {
  Z_[0] = Z0;
}

void ClosedForms::damped(const std::vector<WeightedLevel>& levels, bool hard0, Vec& x) {
  x.setZero(n_);
  gaps_.clear();
  std::fill(damped_.begin(), damped_.end(), 0);
  const std::size_t last = levels.size() - 1;
  for (std::size_t k = 0; k < levels.size(); ++k) {
    const auto& L = levels[k];
    auto& w = work_[k];
    const Mat& Z = Z_[k];
    const bool diag = k == 0 && z0_diag_;
    mul_right(L.J, Z, diag, w.A);
    w.r = L.p;
    w.r.noalias() -= L.J * x;
    const double r_norm = w.r.norm();
    // The fast path also proves σ_min >= threshold, where the adaptive damping is zero;
    // for the request filter, σ_min above its floor, where it does not act; on a
    // least-squares level, σ_min above 2σ_stop, where its stop ramp does not.
    const bool filtered = k == 0 && hard0;
    if (filtered)
      w.alg.compute(w.A, rank_tol_, filter_floor(h_, r_norm), threshold_);
    else
      w.alg.compute(w.A, rank_tol_, threshold_, ls_floor(h_));
    if (w.alg.rank() == 0 || projected_zero(w.alg.fro2(), L.J, Z)) {
      // nothing to move; at a singular point, σ 0 for the levels below
      // (nullspace.damped_closed_form)
      const bool stuck = singular_point(L.J, w.r, L.p, L.curved);
      w.alg.set_zero(stuck);
      if (stuck) gaps_.add(w.alg);
      damped_[k] = stuck && h_ > 0;
    }
    if (w.alg.rank()) {
      double lam2 =
          tikhonov_ +
          (w.alg.fast() ? 0.0 : damping_for(w.alg.sigma_min_kept(), damping_, threshold_));
      w.c.resize(Z.cols());
      const int rank = w.alg.rank();
      bool acted = false, gain = false;
      if (filtered) {  // the request filter, as the cascade's hard level 0
        acted = gain = !w.alg.fast() && h_ > 0 &&
                       request_gain(w.alg.singular_values().head(rank), r_norm, h_,
                                    w.alg.fro2(), lam2, gain_);
      } else {  // ρ of the curved rows and the stop ramp, as the cascade's levels
        const double rho = w.curved.compute(w.A, w.r, L.curved, L.omega, h_, rank_tol_, w.alg);
        lam2 += rho;
        acted = h_ > 0 && (rho > 0.0 || (!w.alg.fast() && in_stop_band(w.alg.sigma_min_kept(),
                                                                          w.alg.fro2())));
        gain = acted && !w.alg.fast();
        if (gain) ramped_gain(w.alg.singular_values().head(rank), lam2, w.alg.fro2(), gain_);
      }
      if (gain)
        w.alg.gain_apply(w.r, gain_, w.c);
      else
        w.alg.pinv_apply(w.r, lam2, w.c);
      const double gamma = gaps_.freeze(1.0, r_norm, h_);
      if (gamma != 1.0) w.c *= gamma;
      add_mul(Z, w.c, diag, x);
      gaps_.add(w.alg);
      damped_[k] = acted;
    }
    if (k < last) {
      w.alg.null_basis(w.Q);
      mul_left(Z, w.Q, diag, Z_[k + 1]);
      if (Z_[k + 1].cols() == 0) break;  // nothing left for the lower levels
    }
  }
}

void ClosedForms::exact(const std::vector<WeightedLevel>& levels, bool hard0,
                        std::vector<std::unique_ptr<LevelSolver>>& ls, const Vec& lo,
                        const Vec& up, Vec& x) {
  // γ of a lower level's step within Z from x (LevelSolver::freeze_).
  auto gamma_of = [&](double request_norm, const Mat& Z) {
    if (!(h_ > 0) || gaps_.empty() || !(request_norm > 0)) return 1.0;
    return gaps_.freeze(bound_gap_(Z, x, lo, up), request_norm, h_);
  };
  x.setZero(n_);
  gaps_.clear();
  std::fill(damped_.begin(), damped_.end(), 0);
  std::size_t k = 0;
  for (; k < levels.size(); ++k) {
    const auto& L = levels[k];
    const Mat& Z = Z_[k];
    const bool diag = k == 0 && z0_diag_;
    if (k == 0 && hard0) {
      auto& w = work_[0];
      mul_right(L.J, Z, diag, w.A);
      const double p_norm = L.p.norm();
      w.alg.compute(w.A, rank_tol_, filter_floor(h_, p_norm));
      w.c.resize(Z.cols());
      const bool acted = !w.alg.fast() && h_ > 0 &&
                         request_gain(w.alg.singular_values(), p_norm, h_, w.alg.fro2(), 0.0,
                                      gain_);
      if (acted)
        w.alg.gain_apply(L.p, gain_, w.c);
      else
        w.alg.pinv_apply(L.p, 0.0, w.c);
      x.setZero(n_);
      add_mul(Z, w.c, diag, x);
      w.alg.null_basis(w.Q);
      mul_left(Z, w.Q, diag, Z_[1]);
      gaps_.add(w.alg);
      damped_[0] = acted;
    } else {
      LevelSolver& s = *ls[k];
      s.unconstrained(L.J, L.p, x, Z, xn_, Z_[k + 1], diag, L.curved, L.omega);
      const double gamma = gamma_of(s.r_norm(), Z);
      if (gamma == 1.0)
        x.swap(xn_);
      else if (gamma >= GAMMA_SKIP)
        x += gamma * (xn_ - x);
      gaps_.add(s.algebra());
      damped_[k] = s.damped();
    }
    if (Z_[k + 1].cols() == 0) break;
  }
  const Mat& Zlast = Z_[std::min(k + 1, levels.size())];
  if (Zlast.cols() && ls_tie_break_needed(levels.size(), hard0)) {
    Wx_.noalias() = ls[0]->Wm() * x;
    g_.noalias() = Zlast.transpose() * Wx_;
    const double gamma = gamma_of(g_.norm(), Zlast);
    if (gamma >= GAMMA_SKIP) {
      if (gamma != 1.0) g_ *= gamma;
      x.noalias() -= Zlast * g_;
    }
  }
}

}  // namespace qpik
