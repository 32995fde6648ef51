// The compiled twin of qpik/qp.py; see velocity_qp.hpp.
#include "velocity_qp.hpp"

#include <cmath>
#include <limits>

namespace qpik {

VelocityQP::VelocityQP(int n, const Mat& Wm, const Mat& Z0, double rank_tol,
                       double regularization, bool z0_diag, double step_damping)
    : n_(n), Z0_(Z0), rank_tol_(rank_tol), h_(step_damping), z0_diag_(z0_diag),
      levels_(n, Wm, regularization, rank_tol, 0.0, step_damping),
      qp_(n), zero_(Vec::Zero(n)) {}

void VelocityQP::set_rows(const Rows* rows) {
  qp_.set_rows(rows);
  levels_.set_rows(rows);
}

Level0 VelocityQP::solve_level(const Mat& J, const Vec& p, const Vec& lo, const Vec& up,
                               Vec& x, Mat& Z, const Vec* start) {
  Level0 out;
  start_point_ = start;
  mul_right(J, Z0_, z0_diag_, B_);
  const double p_norm = p.norm();
  // The fast paths prove every σ above the filter's floor: there it does not act.
  alg_.compute(B_, rank_tol_, filter_floor(h_, p_norm));
  coef_.resize(n_);
  const bool damped = !alg_.fast() && h_ > 0 &&
                      request_gain(alg_.singular_values(), p_norm, h_, alg_.fro2(), 0.0, gain_);
  xp_.setZero(n_);
  double achieved = p_norm;
  if (damped) {  // near a singularity: ask only for what one step delivers
    alg_.gain_apply(p, gain_, coef_);
    add_mul(Z0_, coef_, z0_diag_, xp_);
    Jx_.noalias() = J * xp_;
    achieved = Jx_.norm();
  } else {
    alg_.pinv_apply(p, 0.0, coef_);  // W-weighted pseudo-inverse (eq. 3-49) in y = Lᵀqdot
    add_mul(Z0_, coef_, z0_diag_, xp_);
  }
  alg_.null_basis(Q_);
  mul_left(Z0_, Q_, z0_diag_, Z);
  if (!damped) {
    res_ = p;
    res_.noalias() -= J * xp_;
    const double scale = std::max(1.0, p.size() ? p.cwiseAbs().maxCoeff() : 0.0);
    if (res_.norm() > RANGE_TOL * scale) {  // ṗ outside the range of J
      least_squares_(J, p, lo, up, out, x, Z);
      return out;
    }
  }
  if (qp_.inside(xp_, lo, up)) {
    x = xp_;
  } else {
    const double y2 = coef_.squaredNorm();  // ‖x_p‖²_W
    // ε of the α-QP; with step damping at least ALPHA_EPS_DAMPED·λ₀²/‖J x_p‖²
    // (qp.VelocityQP._eps).
    double eps = ALPHA_EPS / y2;
    if (h_ > 0 && achieved > 0)
      eps = std::max(eps, ALPHA_EPS_DAMPED * h_ * p_norm / (achieved * achieved));
    // (an overflowing ‖x_p‖ is left unscaled, as the reference does; step damping's
    // larger ε prices joint speed on purpose and is not retried)
    const bool ok = y2 > 0 && scaled_(lo, up, eps, std::isfinite(y2) ? std::sqrt(y2) : 1.0,
                                      eps == ALPHA_EPS / y2, out, x, Z);
    if (!ok)
      least_squares_(J, p, lo, up, out, x, Z);
    else if (h_ > 0 && out.alpha < ALPHA_BLEND)
      blend_(J, p, lo, up, out, x, Z);
  }
  if (damped && (out.status == Status::optimal || out.status == Status::scaled)) {
    out.message = out.status == Status::optimal
                      ? "ṗ damped along near-singular directions (eq. 3-38)"
                      : "ṗ damped along near-singular directions (eq. 3-38); ṗ scaled to "
                        "fit the bounds";
    out.status = Status::singular;
  }
  return out;
}

void VelocityQP::least_squares_(const Mat& J, const Vec& p, const Vec& lo, const Vec& up,
                                Level0& out, Vec& x, Mat& Z) {
  // Bounded least squares from x̄ = clip(0) (or the caller's start: a point that
  // satisfies inequality rows clip(0) does not) over the whole space.
  if (start_point_) {
    x = *start_point_;
  } else {
    x = zero_;
    clip(x, lo, up);
  }
  start_ = x;
  Step step = levels_.least_squares(J, p, x, Z0_, Z, lo, up, z0_diag_);
  out.solver = step.solver;
  if (step.status == Status::failed) {
    x = start_;
    out.status = Status::failed;
    out.alpha = 0.0;
    out.message = step.message;
    return;
  }
  const double norm2 = p.squaredNorm();
  Jx_.noalias() = J * x;
  const double alpha = norm2 > 0 ? Jx_.dot(p) / norm2 : 0.0;
  out.status = Status::least_squares;
  out.alpha = std::min(std::max(alpha, 0.0), 1.0);
  out.message = "ṗ is not achievable inside the bounds: bounded least squares";
}

void VelocityQP::blend_(const Mat& J, const Vec& p, const Vec& lo, const Vec& up,
                        Level0& out, Vec& x, Mat& Z) {
  // Below α = ALPHA_BLEND the step moves from the scaled answer to the bounded least-
  // squares one in proportion w = α/ALPHA_BLEND (qp.VelocityQP._blend).
  xs_ = x;
  Zs_ = Z;
  const Level0 scaled = out;
  least_squares_(J, p, lo, up, out, x, Z);
  if (out.status == Status::failed) {
    out = scaled;
    x = xs_;
    Z = Zs_;
    return;
  }
  const double w = scaled.alpha / ALPHA_BLEND;
  x = w * xs_ + (1.0 - w) * x;
  clip(x, lo, up);
  const double norm2 = p.squaredNorm();
  Jx_.noalias() = J * x;
  out.alpha = std::min(std::max(Jx_.dot(p) / norm2, 0.0), 1.0);
  out.message = "ṗ's direction is nearly blocked: the step blends in bounded least squares";
}

bool VelocityQP::scaled_(const Vec& lo, const Vec& up, double eps, double scale,
                         bool retry, Level0& out, Vec& x, Mat& Z) {
  // min ½(α − 2)² + ½ε‖u‖²  s.t.  lo <= α x_p + Z u <= up,  0 <= α <= 1, in v = u/scale
  // (scale = ‖x_p‖_W: variables of one size; qp.VelocityQP._scaled).
  const int d = static_cast<int>(Z.cols());
  H_ = Mat::Zero(d + 1, d + 1);
  H_.diagonal().head(d).setConstant(eps * scale * scale);
  H_(d, d) = 1.0;
  g_ = Vec::Zero(d + 1);
  g_[d] = -2.0;
  C_.resize(n_, d + 1);
  C_.leftCols(d) = scale * Z;
  C_.col(d) = xp_;
  lb_ = Vec::Constant(d + 1, -std::numeric_limits<double>::infinity());
  ub_ = Vec::Constant(d + 1, std::numeric_limits<double>::infinity());
  lb_[d] = 0.0;
  ub_[d] = 1.0;
  z_.resize(d + 1);
  if (!qp_.solve(H_, g_, C_, zero_, lo, up, z_, &lb_, &ub_, 0, false)) return false;
  // ε keeps α* only while ε·u·du/dα < 1: a large null-space part says it may not have
  // (qp.VelocityQP._scaled); a failed or slower second solve keeps the first answer.
  const double share = eps * scale * scale * z_.head(d).squaredNorm();
  if (retry && z_[d] < 1.0 - ALPHA_TOL && share > ALPHA_REG_SHARE) {
    zs_ = z_;
    H_.diagonal().head(d) *= ALPHA_EPS_RETRY;
    if (!qp_.solve(H_, g_, C_, zero_, lo, up, z_, &lb_, &ub_, 0, false) || z_[d] < zs_[d])
      z_ = zs_;
  }
  double alpha = z_[d];
  if (alpha >= 1.0 - ALPHA_TOL) {
    alpha = 1.0;
  } else if (alpha <= ALPHA_MIN) {
    return false;
  } else {
    out.status = Status::scaled;
    out.message = "ṗ scaled to fit the bounds";
  }
  out.alpha = alpha;
  out.solver = COMPILED_QP;
  x = alpha * xp_;
  x.noalias() += scale * (Z * z_.head(d));
  clip(x, lo, up);
  return true;
}

}  // namespace qpik
