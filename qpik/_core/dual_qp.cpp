// Goldfarb–Idnani's dual active-set method; see dual_qp.hpp.
#include "dual_qp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace qpik {

const char* qp_status_name(QPStatus s) {
  switch (s) {
    case QPStatus::optimal: return "optimal";
    case QPStatus::infeasible: return "infeasible";
    case QPStatus::max_iterations: return "iteration cap reached";
    case QPStatus::not_convex: return "Hessian not positive definite";
    case QPStatus::non_finite: return "non-finite iterate";
  }
  return "failed";
}

void DualActiveSetQP::reset(int n, int m) {
  n_ = n;
  m_ = m;
  max_iter_ = 10 * (n + m) + 10;
  llt_ = Eigen::LLT<Mat>(n);
  J_.resize(n, n);
  R_.resize(n, n);
  s_.resize(m);
  u_.resize(n + 1);
  r_.resize(n);
  z_.resize(n);
  d_.resize(n);
  active_.resize(n + 1);
  is_active_.resize(m);
  bound_var_.resize(m);
  bound_coef_.resize(m);
  bound_b_.resize(m);
}

namespace {

// Rows C x + c0 >= 0 (solve).
struct GeneralRows {
  const Eigen::MatrixXd& C;
  const Eigen::VectorXd& c0;
  void slacks(const Eigen::VectorXd& x, Eigen::VectorXd& s) const {
    s.noalias() = C * x;
    s += c0;
  }
  double slack(const Eigen::VectorXd& x, int p) const { return C.row(p).dot(x) + c0[p]; }
  double offset(int p) const { return c0[p]; }
  void jt_normal(const Eigen::MatrixXd& J, int p, Eigen::VectorXd& d) const {
    d.noalias() = J.transpose() * C.row(p).transpose();
  }
};

// Rows a_p (x_{v_p} − b_p) >= 0, a_p = ±1/scale (solve_bounds): Jᵀn_p = a_p J.row(v_p).
struct BoundRows {
  const Eigen::VectorXi& var;
  const Eigen::VectorXd& coef;
  const Eigen::VectorXd& b;
  int m;
  void slacks(const Eigen::VectorXd& x, Eigen::VectorXd& s) const {
    for (int p = 0; p < m; ++p) s[p] = slack(x, p);
  }
  double slack(const Eigen::VectorXd& x, int p) const { return coef[p] * (x[var[p]] - b[p]); }
  double offset(int p) const { return -coef[p] * b[p]; }
  void jt_normal(const Eigen::MatrixXd& J, int p, Eigen::VectorXd& d) const {
    d = coef[p] * J.row(var[p]).transpose();
  }
};

}  // namespace

bool DualActiveSetQP::is_identity_(const Mat& H) {
  for (Eigen::Index j = 0; j < H.cols(); ++j)
    for (Eigen::Index i = 0; i < H.rows(); ++i)
      if (H(i, j) != (i == j ? 1.0 : 0.0)) return false;
  return true;
}

void DualActiveSetQP::givens_(double a, double b, double& c, double& s, double& h) {
  // (not std::hypot, several times slower: a and b are entries of factors of unit-norm
  // rows and of H's, far from overflow)
  h = std::sqrt(a * a + b * b);
  if (h == 0.0) {
    c = 1.0;
    s = 0.0;
    return;
  }
  c = a / h;
  s = b / h;
}

void DualActiveSetQP::add_(int p) {
  // Rotate d = Jᵀn_p so that its part outside the active span, d[q:], becomes one entry
  // d[q] = ‖d[q:]‖; the same rotations on J's columns keep Jᵀn_p = d. Then Jᵀ[N n_p] is
  // upper triangular with the new column d[:q+1].
  for (int j = n_ - 1; j > q_; --j) {
    double c, s, h;
    givens_(d_[j - 1], d_[j], c, s, h);
    if (s == 0.0) continue;
    d_[j - 1] = h;
    d_[j] = 0.0;
    for (int i = 0; i < n_; ++i) {
      const double a = J_(i, j - 1), b = J_(i, j);
      J_(i, j - 1) = c * a + s * b;
      J_(i, j) = c * b - s * a;
    }
  }
  R_.col(q_).head(q_ + 1) = d_.head(q_ + 1);
  active_[q_] = p;
  is_active_[p] = 1;
  ++q_;
}

void DualActiveSetQP::drop_(int k) {
  // Remove column k of R (upper Hessenberg from column k on), then restore the triangle
  // by rotations of rows j, j+1 of R, applied to columns j, j+1 of J alike.
  is_active_[active_[k]] = 0;
  for (int j = k; j + 1 < q_; ++j) {
    R_.col(j).head(q_) = R_.col(j + 1).head(q_);
    active_[j] = active_[j + 1];
    u_[j] = u_[j + 1];
  }
  --q_;
  for (int j = k; j < q_; ++j) {
    double c, s, h;
    givens_(R_(j, j), R_(j + 1, j), c, s, h);
    if (s == 0.0) continue;
    R_(j, j) = h;
    R_(j + 1, j) = 0.0;
    for (int col = j + 1; col < q_; ++col) {
      const double a = R_(j, col), b = R_(j + 1, col);
      R_(j, col) = c * a + s * b;
      R_(j + 1, col) = c * b - s * a;
    }
    for (int i = 0; i < n_; ++i) {
      const double a = J_(i, j), b = J_(i, j + 1);
      J_(i, j) = c * a + s * b;
      J_(i, j + 1) = c * b - s * a;
    }
  }
}

QPStatus DualActiveSetQP::solve(const Mat& H, const Vec& g, const Mat& C, const Vec& c0,
                                Vec& x) {
  iter_ = 0;
  q_ = 0;
  is_active_.setZero();
  J_.setIdentity();
  if (is_identity_(H)) {  // the levels' QPs in coordinates where H = I: L = J = I
    x = -g;
  } else {
    llt_.compute(H);
    if (llt_.info() != Eigen::Success) return QPStatus::not_convex;
    llt_.matrixU().solveInPlace(J_);  // J = L⁻ᵀ: JJᵀ = H⁻¹
    x = g;
    llt_.solveInPlace(x);
    x = -x;  // the unconstrained minimum
  }
  return run_(GeneralRows{C, c0}, x);
}

QPStatus DualActiveSetQP::solve_bounds(const Mat& Linv, const Vec& x0, const Vec& lo,
                                       const Vec& up, const Vec& scale, Vec& x) {
  iter_ = 0;
  q_ = 0;
  is_active_.setZero();
  int finite = 0;
  for (int i = 0; i < n_; ++i) finite += std::isfinite(lo[i]) + std::isfinite(up[i]);
  if (finite != m_)
    throw std::invalid_argument("solve_bounds: reset(n, m) with m the number of finite bounds");
  int p = 0;
  for (int i = 0; i < n_; ++i) {
    if (std::isfinite(lo[i])) {
      bound_var_[p] = i;
      bound_coef_[p] = 1.0 / scale[i];
      bound_b_[p++] = lo[i];
    }
    if (std::isfinite(up[i])) {
      bound_var_[p] = i;
      bound_coef_[p] = -1.0 / scale[i];
      bound_b_[p++] = up[i];
    }
  }
  J_ = Linv.transpose();  // J = L⁻ᵀ: JJᵀ = H⁻¹
  x = x0;
  return run_(BoundRows{bound_var_, bound_coef_, bound_b_, m_}, x);
}

template <class Rows>
QPStatus DualActiveSetQP::run_(const Rows& rows, Vec& x) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  if (!x.allFinite()) return QPStatus::non_finite;
  for (;;) {
    // Step 1: the most violated row, if any beyond the tolerance.
    if (++iter_ > max_iter_) return QPStatus::max_iterations;
    rows.slacks(x, s_);
    int p = -1;
    double worst = 0.0;
    for (int i = 0; i < m_; ++i) {
      if (is_active_[i]) continue;
      const double si = s_[i];
      if (!std::isfinite(si)) return QPStatus::non_finite;
      if (si < -VIOLATION_TOL * std::max(1.0, std::abs(rows.offset(i))) && si < worst) {
        worst = si;
        p = i;
      }
    }
    if (p < 0) return QPStatus::optimal;
    double up = 0.0;  // the multiplier of row p
    // Step 2: move x and the multipliers until row p holds (or the QP proves infeasible).
    for (;;) {
      rows.jt_normal(J_, p, d_);
      const int free = n_ - q_;
      const double d2 = d_.tail(free).squaredNorm();
      const bool dependent = !(d2 > DEPENDENT_TOL * DEPENDENT_TOL * d_.squaredNorm());
      if (!dependent) z_.noalias() = J_.rightCols(free) * d_.tail(free);  // primal step
      if (q_ > 0) {  // dual step: r = R⁻¹ d[:q]
        r_.head(q_) = d_.head(q_);
        R_.topLeftCorner(q_, q_).triangularView<Eigen::Upper>().solveInPlace(r_.head(q_));
      }
      double t1 = inf;  // the longest step that keeps every multiplier >= 0
      int l = -1;
      for (int k = 0; k < q_; ++k) {
        if (r_[k] > 0.0 && u_[k] / r_[k] < t1) {
          t1 = u_[k] / r_[k];
          l = k;
        }
      }
      const double t2 = dependent ? inf : -s_[p] / d2;  // the step that makes row p hold
      if (t1 == inf && t2 == inf) return QPStatus::infeasible;
      const double t = std::min(t1, t2);
      if (q_ > 0) u_.head(q_) -= t * r_.head(q_);
      up += t;
      if (t2 == inf) {  // no primal direction: drop the blocking row, try again
        drop_(l);
      } else {
        x.noalias() += t * z_;
        if (t2 <= t1) {  // row p holds: it joins the active set
          add_(p);
          u_[q_ - 1] = up;
          break;
        }
        drop_(l);  // a partial step: the blocking row leaves
        s_[p] = rows.slack(x, p);
      }
      if (++iter_ > max_iter_) return QPStatus::max_iterations;
    }
    if (!x.allFinite()) return QPStatus::non_finite;
  }
}

}  // namespace qpik
