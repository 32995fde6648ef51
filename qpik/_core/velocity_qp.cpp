// The compiled twin of qpik/qp.py; see velocity_qp.hpp.
#include "velocity_qp.hpp"

#include <cmath>
#include <limits>

namespace qpik {

VelocityQP::VelocityQP(int n, const Mat& Wm, const Mat& Z0, double rank_tol,
                       double regularization, bool z0_diag)
    : n_(n), Z0_(Z0), rank_tol_(rank_tol), z0_diag_(z0_diag),
      levels_(n, Wm, regularization, rank_tol, 0.0),
      qp_(n), zero_(Vec::Zero(n)) {}

Level0 VelocityQP::solve_level(const Mat& J, const Vec& p, const Vec& lo, const Vec& up,
                               Vec& x, Mat& Z) {
  Level0 out;
  mul_right(J, Z0_, z0_diag_, B_);
  alg_.compute(B_, rank_tol_);
  coef_.resize(n_);
  alg_.pinv_apply(p, 0.0, coef_);  // W-weighted pseudo-inverse (eq. 3-49) in y = Lᵀqdot
  xp_.setZero(n_);
  add_mul(Z0_, coef_, z0_diag_, xp_);
  alg_.null_basis(Q_);
  mul_left(Z0_, Q_, z0_diag_, Z);
  res_ = p;
  res_.noalias() -= J * xp_;
  const double scale = std::max(1.0, p.size() ? p.cwiseAbs().maxCoeff() : 0.0);
  if (res_.norm() <= RANGE_TOL * scale) {
    if (inside(xp_, lo, up)) {
      x = xp_;
      return out;
    }
    const double y2 = coef_.squaredNorm();  // ‖x_p‖²_W
    if (y2 > 0 && scaled_(lo, up, y2, out, x, Z)) return out;
  }
  // Bounded least squares from x̄ = clip(0) over the whole space.
  x = zero_;
  clip(x, lo, up);
  start_ = x;
  Step step = levels_.least_squares(J, p, x, Z0_, Z, lo, up, z0_diag_);
  out.solver = step.solver;
  if (step.status == Status::failed) {
    x = start_;
    out.status = Status::failed;
    out.alpha = 0.0;
    out.message = step.message;
    return out;
  }
  const double norm2 = p.squaredNorm();
  Jx_.noalias() = J * x;
  const double alpha = norm2 > 0 ? Jx_.dot(p) / norm2 : 0.0;
  out.status = Status::least_squares;
  out.alpha = std::min(std::max(alpha, 0.0), 1.0);
  out.message = "ṗ is not achievable inside the bounds: bounded least squares";
  return out;
}

bool VelocityQP::scaled_(const Vec& lo, const Vec& up, double y2, Level0& out, Vec& x,
                         Mat& Z) {
  // min ½(α − 2)² + ½ε‖u‖²  s.t.  lo <= α x_p + Z u <= up,  0 <= α <= 1.
  const int d = static_cast<int>(Z.cols());
  H_ = Mat::Zero(d + 1, d + 1);
  H_.diagonal().head(d).setConstant(ALPHA_EPS / y2);
  H_(d, d) = 1.0;
  g_ = Vec::Zero(d + 1);
  g_[d] = -2.0;
  C_.resize(n_, d + 1);
  C_.leftCols(d) = Z;
  C_.col(d) = xp_;
  lb_ = Vec::Constant(d + 1, -std::numeric_limits<double>::infinity());
  ub_ = Vec::Constant(d + 1, std::numeric_limits<double>::infinity());
  lb_[d] = 0.0;
  ub_[d] = 1.0;
  z_.resize(d + 1);
  if (!qp_.solve(H_, g_, C_, zero_, lo, up, z_, &lb_, &ub_)) return false;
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
  out.solver = "eiquadprog";
  x = alpha * xp_;
  x.noalias() += Z * z_.head(d);
  clip(x, lo, up);
  return true;
}

}  // namespace qpik
