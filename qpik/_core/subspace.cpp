// The compiled twin of qpik/subspace.py; see subspace.hpp.
#include "subspace.hpp"

#include <cmath>
#include <limits>

namespace qpik {

const char* status_name(Status s) {
  switch (s) {
    case Status::optimal: return "optimal";
    case Status::scaled: return "scaled";
    case Status::least_squares: return "least_squares";
    case Status::failed: return "failed";
    case Status::singular: return "singular";
    case Status::relaxed: return "relaxed";
  }
  return "failed";
}

bool inside(const Vec& x, const Vec& lo, const Vec& up) {
  return (x.array() >= lo.array()).all() && (x.array() <= up.array()).all();
}

void clip(Vec& x, const Vec& lo, const Vec& up) {
  x = x.cwiseMax(lo).cwiseMin(up);
}

// Orthonormal basis (columns of Q) of the range of the orthogonal projector P of rank k:
// pivoted Gram–Schmidt on P's columns (each column of P lies in its range).
void projector_basis(const Mat& P, int k, Mat& Q) {
  const Eigen::Index d = P.rows();
  Q.resize(d, k);
  for (int j = 0; j < k; ++j) {
    Eigen::Index best = 0;
    double best2 = -1.0;
    for (Eigen::Index i = 0; i < d; ++i) {  // the column with the largest residual
      double r2 = P(i, i);
      for (int l = 0; l < j; ++l) r2 -= Q(i, l) * Q(i, l);
      if (r2 > best2) {
        best2 = r2;
        best = i;
      }
    }
    auto q = Q.col(j);
    q = P.col(best);
    for (int pass = 0; pass < 2; ++pass)  // classical Gram–Schmidt, twice
      for (int l = 0; l < j; ++l) q -= Q.col(l).dot(q) * Q.col(l);
    q.normalize();
  }
}

void LevelAlgebra::compute(const Eigen::Ref<const Mat>& A, double rank_tol,
                           double sigma_floor, double relative_floor) {
  m_ = static_cast<int>(A.rows());
  d_ = static_cast<int>(A.cols());
  A_ = A;
  fro2_ = A_.squaredNorm();
  have_svd_ = false;
  lam2_ = -1.0;
  refine_ = false;
  singular_point_ = false;
  sigma_min_ = std::numeric_limits<double>::quiet_NaN();
  if (!(fro2_ > 0.0)) {
    rank_ = 0;
    mode_ = Mode::cholesky;
    sigma_min_ = lb_ = 0.0;
    return;
  }
  row_form_ = m_ <= d_;
  rank_ = std::min(m_, d_);
  const double tau = std::max({rank_tol * std::sqrt(fro2_), sigma_floor,
                               relative_floor * std::sqrt(fro2_)});
  if (cholesky_(tau)) {
    mode_ = Mode::cholesky;
    return;
  }
  if (qr_(tau)) {
    mode_ = Mode::qr;
    return;
  }
  mode_ = Mode::svd;
  svd_(rank_tol);
}

bool LevelAlgebra::cholesky_(double tau) {
  // G (see gram_of_columns), then two Cholesky factorisations: of G − cI, whose
  // success proves σ_min² > c (c far above G's rounding, ε‖A‖²_F), and of G itself.
  if (row_form_) {
    G_.noalias() = A_.lazyProduct(A_.transpose());  // (coefficient-wise: no packing)
    G_.triangularView<Eigen::StrictlyUpper>() = G_.transpose();
  } else {
    gram_of_columns(A_, G_);
  }
  // A wide level's null basis needs the well-conditioned case; a tall level is refined.
  const double floor = (row_form_ ? GRAM_MIN : GRAM_REFINED_MIN) * fro2_;
  const double c = std::max(4.0 * tau * tau, floor);
  Gl_ = G_;
  Gl_.diagonal().array() -= c;
  llt_.compute(Gl_);
  if (llt_.info() != Eigen::Success) return false;
  lb_ = std::sqrt(c) * (1.0 - 1e-12);  // σ_min² > c
  // A tall level is always refined (two products and a solve) and factorises G itself
  // only if asked for λ = 0; a wide one needs G's factor for its null basis.
  refine_ = !row_form_;
  gram_factored_ = false;
  if (row_form_) factor_gram_();
  return true;
}

void LevelAlgebra::factor_gram_() {
  llt_.compute(G_);
  gram_factored_ = true;
}

bool LevelAlgebra::qr_(double tau) {
  if (row_form_)
    qr_solver_.compute(A_.transpose());  // Aᵀ = Q R, A = Rᵀ Qᵀ: σ(A) = σ(R)
  else
    qr_solver_.compute(A_);  // A = Q R
  const int k = rank_;
  R_ = qr_solver_.matrixQR().topRows(k).triangularView<Eigen::Upper>();
  if (!(R_.diagonal().cwiseAbs().minCoeff() > 0.0)) return false;
  Rinv_ = R_.triangularView<Eigen::Upper>().solve(Mat::Identity(k, k));
  if (!Rinv_.allFinite()) return false;
  lb_ = (1.0 - 1e-12) / Rinv_.norm();  // σ_min(R) >= 1/‖R⁻¹‖_F
  return lb_ > tau;
}

void LevelAlgebra::svd_(double rank_tol) {
  svd_solver_.compute(A_, Eigen::ComputeFullU | Eigen::ComputeFullV);
  have_svd_ = true;
  const Vec& s = svd_solver_.singularValues();
  const double tau = rank_tol * std::sqrt(fro2_);
  rank_ = 0;
  for (Eigen::Index i = 0; i < s.size(); ++i)
    if (s[i] > tau) ++rank_;
  sigma_min_ = lb_ = rank_ ? s[rank_ - 1] : 0.0;
}

double LevelAlgebra::sigma_min_exact() {
  if (rank_ == 0) return 0.0;  // (a singular point's σ: 0)
  if (mode_ == Mode::svd) return sigma_min_;
  return svd().singularValues()[rank_ - 1];  // rank = min(m, d) on the fast paths
}

bool LevelAlgebra::sigma_min_below(double s) {
  if (singular_point_) return s > 0.0;
  if (rank_ == 0 || lb_ >= s) return false;
  if (mode_ == Mode::svd) return sigma_min_ < s;
  if (mode_ == Mode::cholesky) {
    // G's rounding is ε‖A‖²_F per entry; beyond it a factorisation decides either way.
    const double c = s * s;
    const double margin = 1e-8 * c + 64.0 * std::numeric_limits<double>::epsilon() * fro2_;
    Gt_ = G_;
    Gt_.diagonal().array() -= c + margin;
    llt_test_.compute(Gt_);
    if (llt_test_.info() == Eigen::Success) {  // σ_min² > c + margin: a better bound
      lb_ = s;
      return false;
    }
    Gt_ = G_;
    Gt_.diagonal().array() -= c - margin;
    llt_test_.compute(Gt_);
    if (llt_test_.info() != Eigen::Success) return true;  // σ_min² < c − margin
  } else if (R_.diagonal().cwiseAbs().minCoeff() < s) {
    return true;  // σ_min(R) <= |Rᵢᵢ|, the eigenvalues of a triangular R
  }
  return sigma_min_exact() < s;
}

void LevelAlgebra::gain_apply(const Eigen::Ref<const Vec>& y, const Vec& gain,
                              Eigen::Ref<Vec> c) {
  const auto& U = svd_solver_.matrixU();
  const auto& V = svd_solver_.matrixV();
  const Eigen::Index k = gain.size();
  t_.noalias() = U.leftCols(k).transpose() * y;
  t_.array() *= gain.array();
  c.noalias() = V.leftCols(k) * t_;
}

const Eigen::JacobiSVD<Mat>& LevelAlgebra::svd() {
  if (!have_svd_) {
    svd_solver_.compute(A_, Eigen::ComputeFullU | Eigen::ComputeFullV);
    have_svd_ = true;
  }
  return svd_solver_;
}

const Mat& LevelAlgebra::damped_factor_(double lam2) {
  const int k = static_cast<int>(R_.rows());
  S_.resize(2 * k, k);
  S_.topRows(k) = R_;
  S_.bottomRows(k).setZero();
  S_.bottomRows(k).diagonal().setConstant(std::sqrt(lam2));
  qr2_.compute(S_);
  Rt_ = qr2_.matrixQR().topRows(k).triangularView<Eigen::Upper>();
  return Rt_;
}

const Eigen::LLT<Mat>& LevelAlgebra::damped_llt(double lam2) {
  if (lam2 != lam2_) {
    Gl_ = G_;
    Gl_.diagonal().array() += lam2;
    llt_damped_.compute(Gl_);
    lam2_ = lam2;
  }
  return llt_damped_;
}

void LevelAlgebra::pinv_apply(const Eigen::Ref<const Vec>& y, double lam2,
                              Eigen::Ref<Vec> c) {
  if (rank_ == 0) {
    c.setZero();
    return;
  }
  if (mode_ == Mode::cholesky) {
    // Row form: c = Aᵀ(AAᵀ + λ²I)⁻¹y; column form: c = (AᵀA + λ²I)⁻¹Aᵀy.
    if (!(lam2 > 0) && !gram_factored_) factor_gram_();
    const Eigen::LLT<Mat>* f = &llt_;
    if (lam2 > 0) f = &damped_llt(lam2);
    if (row_form_) {
      t_ = f->solve(y);
      c.noalias() = A_.transpose() * t_;
    } else {
      t_.noalias() = A_.transpose() * y;
      c = f->solve(t_);
      if (refine_) {  // c += (G + λ²I)⁻¹ (Aᵀ(y − A c) − λ²c), the residual through A
        u_ = y;
        u_.noalias() -= A_ * c;
        t_.noalias() = A_.transpose() * u_;
        t_ -= lam2 * c;
        c += f->solve(t_);
      }
    }
    return;
  }
  if (mode_ == Mode::qr) {
    const int k = static_cast<int>(R_.rows());
    if (row_form_) {
      // c = Aᵀ(AAᵀ + λ²I)⁻¹y = Q R (RᵀR + λ²I)⁻¹ y, and Q R⁻ᵀ y when λ = 0.
      if (lam2 > 0) {
        const Mat& Rt = damped_factor_(lam2);
        t_ = Rt.triangularView<Eigen::Upper>().transpose().solve(y);
        Rt.triangularView<Eigen::Upper>().solveInPlace(t_);
        t_ = R_.triangularView<Eigen::Upper>() * t_;
      } else {
        t_ = R_.triangularView<Eigen::Upper>().transpose().solve(y);
      }
      u_ = Vec::Zero(d_);
      u_.head(k) = t_;
      c = qr_solver_.householderQ() * u_;
    } else {
      // c = (AᵀA + λ²I)⁻¹Aᵀy = (RᵀR + λ²I)⁻¹ Rᵀ (Qᵀy)_k, and R⁻¹(Qᵀy)_k when λ = 0.
      u_ = qr_solver_.householderQ().transpose() * y;
      t_ = u_.head(k);
      if (lam2 > 0) {
        t_ = R_.triangularView<Eigen::Upper>().transpose() * t_;
        const Mat& Rt = damped_factor_(lam2);
        Rt.triangularView<Eigen::Upper>().transpose().solveInPlace(t_);
        Rt.triangularView<Eigen::Upper>().solveInPlace(t_);
      } else {
        R_.triangularView<Eigen::Upper>().solveInPlace(t_);
      }
      c = t_;
    }
    return;
  }
  const auto& U = svd_solver_.matrixU();
  const auto& V = svd_solver_.matrixV();
  const auto s = svd_solver_.singularValues().head(rank_).array();
  t_.noalias() = U.leftCols(rank_).transpose() * y;
  if (lam2 > 0)
    t_.array() *= s / (s * s + lam2);
  else
    t_.array() /= s;
  c.noalias() = V.leftCols(rank_) * t_;
}

void LevelAlgebra::q_transpose_apply(const Eigen::Ref<const Vec>& y, Eigen::Ref<Vec> out) {
  u_ = qr_solver_.householderQ().transpose() * y;
  out = u_.head(d_);
}

void LevelAlgebra::truncated_apply(const Eigen::Ref<const Vec>& w, Eigen::Ref<Vec> out) {
  if (mode_ != Mode::svd || rank_ == 0) {
    if (rank_ == 0)
      out.setZero();
    else
      out.noalias() = A_ * w;
    return;
  }
  const auto& U = svd_solver_.matrixU();
  const auto& V = svd_solver_.matrixV();
  t_.noalias() = V.leftCols(rank_).transpose() * w;
  t_.array() *= svd_solver_.singularValues().head(rank_).array();
  out.noalias() = U.leftCols(rank_) * t_;
}

void LevelAlgebra::null_basis(Mat& Q) {
  const int k = d_ - rank_;
  if (k == 0) {
    Q.resize(d_, 0);
    return;
  }
  if (rank_ == 0) {
    Q = Mat::Identity(d_, d_);
    return;
  }
  if (mode_ == Mode::cholesky) {  // row form, rank = m < d: P = I − Aᵀ(AAᵀ)⁻¹A = I − XᵀX
    X_ = A_;  // (a buffer of its own: Gl_ keeps G's size, no reallocation per step)
    llt_.matrixL().solveInPlace(X_);  // X = L⁻¹A (m x d)
    gram_of_columns(X_, P_);
    P_ = -P_;
    P_.diagonal().array() += 1.0;
    projector_basis(P_, k, Q);
    return;
  }
  if (mode_ == Mode::qr) {  // row form: the last d − m columns of Q span null(A)
    Q.resize(d_, k);
    for (int j = 0; j < k; ++j) {  // column by column: no workspace allocation
      e_ = Vec::Zero(d_);
      e_[rank_ + j] = 1.0;
      Q.col(j).noalias() = qr_solver_.householderQ() * e_;
    }
    return;
  }
  Q = svd_solver_.matrixV().rightCols(k);
}

// -- SubspaceQP ---------------------------------------------------------------------
SubspaceQP::Work& SubspaceQP::work_(int d, int rows) {
  auto& slot = work_map_[{d, rows}];
  if (!slot) {
    slot = std::make_unique<Work>();
    slot->qp.reset(d, rows);
    slot->CI.resize(rows, d);
    slot->ci0.resize(rows);
    slot->x.resize(d);
  }
  return *slot;
}

void SubspaceQP::set_rows(const Rows* rows) {
  rows_ = rows;
  if (rows && rows->G.rows() > GB_.rows()) {
    // sized once for every QP of a step: at most n + 1 variables (the α-QP's)
    GB_.resize(rows->G.rows(), n_ + 1);
    Gx_.resize(rows->G.rows());
  }
}

bool SubspaceQP::inside(const Vec& x, const Vec& lo, const Vec& up) const {
  if (!qpik::inside(x, lo, up)) return false;
  if (!rows_ || rows_->m == 0) return true;
  for (int i = 0; i < rows_->m; ++i) {
    const double h = rows_->h[i];
    if (!(rows_->G.row(i).dot(x) <= h + ROW_SLACK * std::max(1.0, std::abs(h)))) return false;
  }
  return true;
}

bool SubspaceQP::solve(const Mat& H, const Vec& g, const Mat& B, const Vec& xbar,
                       const Vec& lo, const Vec& up, Vec& c, const Vec* lb,
                       const Vec* ub, int inequality_rows, bool hold) {
  const int d = static_cast<int>(B.cols());
  const int nb = static_cast<int>(B.rows());
  const int m = rows_ ? rows_->m : 0;
  // The inequality rows join the bounds' rows: G B c <= h − G x̄ (subspace.SubspaceQP).
  auto GB = GB_.topLeftCorner(m, d);
  auto Gx = Gx_.head(m);
  if (m) {
    GB.noalias() = rows_->G.topRows(m) * B;
    Gx.noalias() = rows_->G.topRows(m) * xbar;
  }
  // Rows of unit norm, a zero row (a joint this level cannot move) left out (see
  // subspace.SubspaceQP.solve).
  norm_ = B.rowwise().norm();
  int rows = 0;
  for (int i = 0; i < nb; ++i)
    if (norm_[i] > 0.0) rows += std::isfinite(lo[i]) + std::isfinite(up[i]);
  for (int i = 0; i < m; ++i) rows += GB.row(i).norm() > 0.0;
  if (lb)
    for (int j = 0; j < d; ++j) rows += std::isfinite((*lb)[j]) + std::isfinite((*ub)[j]);
  Work& w = work_(d, rows);
  int r = 0;
  // The solver's rows read CI c + ci0 >= 0; each bound relaxed by RELAX·max(1, |b|)
  // against degenerate vertices (see subspace.RELAX).
  for (int i = 0; i < m; ++i) {
    const double nrm = GB.row(i).norm();
    if (!(nrm > 0.0)) continue;
    const double h = rows_->h[i];
    // held where x̄ is if x̄ violates it a little already (subspace.SubspaceQP.solve)
    w.CI.row(r) = -(1.0 / nrm) * GB.row(i);
    w.ci0[r++] = ((hold ? std::max(h - Gx[i], 0.0) : h - Gx[i]) +
                  RELAX * std::max(1.0, std::abs(h))) / nrm;
  }
  for (int i = 0; i < nb; ++i) {
    if (!(norm_[i] > 0.0)) continue;
    const double s = 1.0 / norm_[i];
    if (std::isfinite(lo[i])) {
      w.CI.row(r) = s * B.row(i);
      w.ci0[r++] = s * (xbar[i] - (lo[i] - RELAX * std::max(1.0, std::abs(lo[i]))));
    }
    if (std::isfinite(up[i])) {
      // inequality rows (the last ones) held where x̄ is if it violates them already
      const double slack =
          RELAX * std::max(1.0, std::abs(up[i])) +
          (hold && i >= nb - inequality_rows ? std::max(xbar[i] - up[i], 0.0) : 0.0);
      w.CI.row(r) = -s * B.row(i);
      w.ci0[r++] = s * (up[i] + slack - xbar[i]);
    }
  }
  if (lb) {
    for (int j = 0; j < d; ++j) {
      if (std::isfinite((*lb)[j])) {
        w.CI.row(r).setZero();
        w.CI(r, j) = 1.0;
        w.ci0[r++] = -(*lb)[j];
      }
      if (std::isfinite((*ub)[j])) {
        w.CI.row(r).setZero();
        w.CI(r, j) = -1.0;
        w.ci0[r++] = (*ub)[j];
      }
    }
  }
  const QPStatus st = w.qp.solve(H, g, w.CI, w.ci0, w.x);
  if (st != QPStatus::optimal) {
    status_ = qp_status_name(st);
    return false;
  }
  c = w.x;
  status_ = "";
  active_ = w.qp.active_size();
  return true;
}

// -- LevelSolver --------------------------------------------------------------------
// -- Gaps, BoundGap -------------------------------------------------------------------
double Gaps::freeze(double bg, double request_norm, double h) const {
  if (v_.empty() || !(h > 0.0) || !(request_norm > 0.0)) return 1.0;
  if (!(bg > 0.0)) return 0.0;  // a bound row the levels above fixed entirely
  // γ = 1 wherever σ·bg >= edge: only levels whose lower bound is below edge/bg matter.
  const double threshold = 2.0 * FREEZE_RATIO * h * request_norm / bg;
  double sigma = std::numeric_limits<double>::infinity();
  for (LevelAlgebra* a : v_)
    if (a->sigma_min_below(threshold)) sigma = std::min(sigma, a->sigma_min_exact());
  return qpik::freeze(sigma * bg, request_norm, h);
}

double BoundGap::operator()(const Mat& Z, const Vec& x, const Vec& lo, const Vec& up) {
  const int n = static_cast<int>(x.size()), d = static_cast<int>(Z.cols());
  at_.resize(static_cast<std::size_t>(n));
  int k = 0;
  for (int i = 0; i < n; ++i) {
    const bool at = (std::isfinite(lo[i]) && x[i] <= lo[i] + 1e-9 * std::max(1.0, std::abs(lo[i]))) ||
                    (std::isfinite(up[i]) && x[i] >= up[i] - 1e-9 * std::max(1.0, std::abs(up[i])));
    if (at && Z.row(i).norm() > ROW_TOL) at_[static_cast<std::size_t>(k++)] = i;
  }
  if (k == 0 || d == 0) return 1.0;
  auto& slot = work_[{k, d}];
  if (!slot) {
    slot = std::make_unique<Work>();
    slot->M.resize(k, d);
    slot->svd = Eigen::JacobiSVD<Mat>(k, d);  // singular values only
  }
  for (int j = 0; j < k; ++j) slot->M.row(j) = Z.row(at_[static_cast<std::size_t>(j)]);
  slot->svd.compute(slot->M);
  return std::min(1.0, slot->svd.singularValues()[std::min(k, d) - 1]);
}

// -- LevelSolver --------------------------------------------------------------------
LevelSolver::LevelSolver(int n, const Mat& Wm, double regularization, double rank_tol,
                         double tikhonov, double step_damping)
    : n_(n), Wm_(Wm), regularization_(regularization), rank_tol_(rank_tol),
      tikhonov_(tikhonov), h_(tikhonov > 0 ? 0.0 : step_damping), qp_(n) {}

double CurvedDamping::compute(const Mat& A, const Vec& r, const std::vector<int>* rows,
                              double omega, double h, double rank_tol, LevelAlgebra& alg) {
  if (!(h > 0.0)) return 0.0;
  const double scale = 1.0 / std::sqrt(omega);
  double rho = 0.0, sigma0 = 0.0, smin = 0.0;
  if (!rows) {  // Â = A/√ω: A's own algebra decides (σ̂ < σ₀ where σ < σ₀√ω)
    rho = h * r.norm() * scale;
    if (!(rho > 0.0) || alg.rank() == 0) return 0.0;
    sigma0 = SIGMA0_RATIO * std::sqrt(rho);
    if (!alg.sigma_min_below(sigma0 / scale)) return 0.0;
    smin = alg.sigma_min_exact() * scale;
  } else {
    const int mc = static_cast<int>(rows->size());
    if (mc == 0) return 0.0;
    Ac_.resize(mc, A.cols());
    rc_.resize(mc);
    for (int i = 0; i < mc; ++i) {
      const int row = (*rows)[static_cast<std::size_t>(i)];
      Ac_.row(i) = scale * A.row(row);
      rc_[i] = scale * r[row];
    }
    rho = h * rc_.norm();
    if (!(rho > 0.0)) return 0.0;
    sigma0 = SIGMA0_RATIO * std::sqrt(rho);
    alg_c_.compute(Ac_, rank_tol, sigma0);  // a fast path proves every σ above σ₀
    if (alg_c_.rank() == 0 || alg_c_.fast()) return 0.0;
    smin = alg_c_.sigma_min_kept();
  }
  const double beta = 1.0 - smin * smin / (sigma0 * sigma0);
  return beta > 0.0 ? omega * beta * rho : 0.0;
}

bool LevelSolver::unconstrained(const Mat& J, const Vec& p, const Vec& x, const Mat& Z,
                                Vec& x_new, Mat& Znext, bool z_diag,
                                const std::vector<int>* curved, double omega,
                                double rho_min, bool step) {
  mul_right(J, Z, z_diag, A_);
  r_ = p;
  r_.noalias() -= J * x;
  r_norm_ = r_.norm();
  // The fast paths prove σ > 2σ_stop, where the stop ramp does not act; ρ of the curved
  // rows (CurvedDamping) on every direction, 0 away from their singularities
  // (subspace.LevelSolver.unconstrained); "damped" (status singular) where it acts.
  alg_.compute(A_, rank_tol_, 0.0, ls_floor(h_));
  damped_ = false;
  if (alg_.rank() == 0 || projected_zero(alg_.fro2(), J, Z)) {
    // A = 0: nothing to move (subspace.LevelSolver.unconstrained)
    const bool stuck = singular_point(J, r_, p, curved);
    alg_.set_zero(stuck);
    damped_ = stuck && h_ > 0;
    rho_ = 0.0;
    x_new = x;
    Znext = Z;
    return false;
  }
  rho_ = std::max(rho_min, curved_.compute(A_, r_, curved, omega, h_, rank_tol_, alg_));
  const int d = static_cast<int>(Z.cols());
  c_.resize(d);
  if (tikhonov_ > 0) {  // w = ZᵀWx (the QP's gradient takes it too)
    Wx_.noalias() = Wm_ * x;
    mul_transpose(Z, Wx_, z_diag, w_);
  }
  if (!step) {
    alg_.null_basis(Q_);
    mul_left(Z, Q_, z_diag, Znext);
    return true;
  }
  if (tikhonov_ > 0) {
    // c = V_r s/(s² + t) U_rᵀ (r + A_r w) − w: the damping pulls x̄ + Zc toward 0 (see
    // subspace.LevelSolver.unconstrained).
    y_.resize(r_.size());
    alg_.truncated_apply(w_, y_);
    y_ += r_;
    alg_.pinv_apply(y_, tikhonov_, c_);
    c_ -= w_;
  } else {
    const double lam2 = regularization_ * alg_.fro2() + rho_;
    damped_ = h_ > 0 && (rho_ > 0.0 || (!alg_.fast() && in_stop_band(alg_.sigma_min_kept(),
                                                                      alg_.fro2())));
    if (damped_ && !alg_.fast()) {  // the stop ramp on top of the damping
      ramped_gain(alg_.singular_values().head(alg_.rank()), lam2, alg_.fro2(), gain_);
      alg_.gain_apply(r_, gain_, c_);
    } else {
      alg_.pinv_apply(r_, lam2, c_);
    }
  }
  x_new = x;
  add_mul(Z, c_, z_diag, x_new);
  alg_.null_basis(Q_);
  mul_left(Z, Q_, z_diag, Znext);
  return true;
}

double LevelSolver::free_damping_(const Mat& J, const Vec& x, const Mat& Z, const Vec& lo,
                                  const Vec& up, const std::vector<int>* curved,
                                  double omega) {
  room_share(x, xn_, lo, up, share_);
  SZ_.noalias() = share_.asDiagonal() * Z;
  A_free_.noalias() = J * SZ_;
  if (!curved) alg_free_.compute(A_free_, rank_tol_, 0.0, ls_floor(h_));
  return free_curved_.compute(A_free_, r_, curved, omega, h_, rank_tol_, alg_free_);
}

double LevelSolver::freeze_(const Gaps* gaps, double request_norm, const Mat& Z,
                            const Vec& x, const Vec& lo, const Vec& up) {
  if (!(h_ > 0) || gaps == nullptr || gaps->empty() || !(request_norm > 0)) return 1.0;
  return gaps->freeze(bound_gap_(Z, x, lo, up), request_norm, h_);
}

Step LevelSolver::least_squares(const Mat& J, const Vec& p, Vec& x, const Mat& Z,
                                Mat& Znext, const Vec& lo, const Vec& up, bool z_diag,
                                const Gaps* gaps, const std::vector<int>* curved,
                                double omega) {
  Step out;
  // Bounds held the last step's answer and no damping asks for the unconstrained step
  // (h = 0): the QP below, whose first iterate that step is, decides at once.
  const bool to_qp = bounded_last_ && !(h_ > 0);
  bounded_last_ = false;
  if (!unconstrained(J, p, x, Z, xn_, Znext, z_diag, curved, omega, 0.0, !to_qp)) {
    out.solver = "none";
    if (damped_) out.status = Status::singular;
    return out;
  }
  if (damped_) out.status = Status::singular;
  const double gamma = freeze_(gaps, r_norm_, Z, x, lo, up);
  if (gamma < GAMMA_SKIP) {  // frozen: the higher levels' answer stands
    out.solver = "none";
    return out;
  }
  const auto closed_form = [&]() {  // x̄ + γ(x_new − x̄) where x_new is inside the bounds
    if (!qp_.inside(xn_, lo, up)) return false;
    if (gamma == 1.0)
      x = xn_;
    else
      x += gamma * (xn_ - x);
    return true;
  };
  if (!to_qp && closed_form()) return out;
  if (h_ > 0 && (!curved || !curved->empty())) {
    // The step leaves the bounds: where the joints they leave free are near a
    // singularity that the whole level's rows hide (a shoulder at its limit, the elbow
    // stretched), damp for those (singular.room_share).
    const double rho = free_damping_(J, x, Z, lo, up, curved, omega);
    if (rho > rho_) {
      unconstrained(J, p, x, Z, xn_, Znext, z_diag, curved, omega, rho);
      out.status = Status::singular;
      if (closed_form()) return out;
    }
  }
  const int d = static_cast<int>(Z.cols());
  const int rank = alg_.rank();
  // ρ (CurvedDamping) joins the floor μ on the range and the weight of the null space (the
  // reference's H).
  const double mu = (tikhonov_ > 0 ? tikhonov_ : regularization_ * alg_.fro2()) + rho_;
  // The QP in coordinates where its Hessian is well conditioned (the same QP as the
  // reference's, rotated or scaled: its solution does not depend on the basis).
  if (alg_.tall_cholesky() && !alg_.refined()) {
    // Well conditioned (σ_min² >= GRAM_MIN‖A‖²): the Gram matrix itself.
    H_ = alg_.gram();
    H_.diagonal().array() += mu;
    g_.noalias() = -A_.transpose() * r_;
    if (tikhonov_ > 0) g_ += tikhonov_ * w_;
    B_ = Z;
  } else if (alg_.tall_cholesky()) {
    // Less well conditioned: in w = L̃ᵀc with L̃L̃ᵀ = AᵀA + μI (from the unconstrained
    // step, the same μ) the Hessian is I.
    const auto& f = alg_.damped_llt(mu);  // (the unconstrained step's, where it ran)
    g_.noalias() = -A_.transpose() * r_;
    if (tikhonov_ > 0) g_ += tikhonov_ * w_;
    if (z_diag && !(qp_.rows() && qp_.rows()->m > 0)) {
      Step step = bounds_step_(f, x, Z, lo, up, gamma);
      if (step.status != Status::failed) step.status = out.status;
      bounded_last_ = step.status != Status::failed && bounds_qp_.active_size() > 0;
      return step;
    }
    f.matrixL().solveInPlace(g_);
    H_ = Mat::Identity(d, d);
    if (z_diag) {
      lower_solve_diagonal(f.matrixLLT(), Z.diagonal(), Bt_);
    } else {
      Bt_ = Z.transpose();
      f.matrixL().solveInPlace(Bt_);  // B = Z L̃⁻ᵀ, computed as (L̃⁻¹ Zᵀ)ᵀ
    }
    B_ = Bt_.transpose();
  } else if (alg_.tall_qr()) {
    // A = Q R: in w = R c the objective is ‖w − Qᵀr‖² + μ‖R⁻¹w‖², Hessian I + μR⁻ᵀR⁻¹.
    const Mat& Ri = alg_.Rinv();
    H_.noalias() = mu * Ri.transpose() * Ri;
    H_.diagonal().array() += 1.0;
    g_.resize(d);
    alg_.q_transpose_apply(r_, g_);
    g_ = -g_;
    if (tikhonov_ > 0) g_.noalias() += tikhonov_ * (Ri.transpose() * w_);
    B_.noalias() = Z * Ri;  // x̄ + Z c = x̄ + (Z R⁻¹) w
  } else {
    // The reference's rotated coordinates: the Hessian is diagonal and the gradient is
    // exactly zero on the null space of A (no round-off amplified by the small weight).
    const auto& svd = alg_.svd();
    const auto& V = svd.matrixV();
    const auto s = svd.singularValues().head(rank);
    H_ = Mat::Zero(d, d);
    H_.diagonal().setConstant((tikhonov_ > 0 ? tikhonov_ : NULL_WEIGHT * alg_.fro2()) + rho_);
    H_.diagonal().head(rank) = s.array().square() + mu;
    g_ = Vec::Zero(d);
    g_.head(rank) = -(s.array() * (svd.matrixU().leftCols(rank).transpose() * r_).array())
                         .matrix();
    if (damped_)
      for (int i = 0; i < rank; ++i) g_[i] *= stop_ramp(s[i], alg_.fro2());
    if (tikhonov_ > 0) g_.noalias() += tikhonov_ * (V.transpose() * w_);
    B_.noalias() = Z * V;
  }
  Step step = bounded_step_(
      B_, x, lo, up, "level kept the higher levels' answer: compiled QP failed",
      gamma);
  if (step.status != Status::failed) step.status = out.status;
  bounded_last_ = step.status != Status::failed && qp_.active() > 0;
  return step;
}

Step LevelSolver::bounded_step_(const Mat& B, Vec& x, const Vec& lo, const Vec& up,
                                const char* failure, double gamma) {
  // x̄ + γ B c with c from the QP on H_, g_ (x kept, status failed, if it has no
  // solution); x̄ and x̄ + B c lie in the box, so does every point between them.
  Step out;
  out.solver = COMPILED_QP;
  c_.resize(B.cols());
  if (!qp_.solve(H_, g_, B, x, lo, up, c_)) {
    out.status = Status::failed;
    out.message = failure;
    return out;
  }
  if (gamma != 1.0) c_ *= gamma;
  x.noalias() += B * c_;
  clip(x, lo, up);
  return out;
}

Step LevelSolver::bounds_step_(const Eigen::LLT<Mat>& f, Vec& x, const Mat& Z,
                               const Vec& lo, const Vec& up, double gamma) {
  Step out;
  out.solver = COMPILED_QP;
  const int n = static_cast<int>(x.size());
  if (ones_.size() != n) ones_ = Vec::Ones(n);
  lower_solve_diagonal(f.matrixLLT(), ones_, Linv_);  // L̃⁻¹
  c0_ = f.solve(g_);
  c0_ = -c0_;  // the unconstrained minimum −H⁻¹g
  lo_c_.resize(n);
  up_c_.resize(n);
  scale_.resize(n);
  int rows = 0;
  for (int i = 0; i < n; ++i) {
    // x_i within its bounds, relaxed by RELAX as SubspaceQP's rows; the w form's row of
    // bound i is ±z_i (L̃⁻ᵀ)_i, of norm z_i ‖L̃⁻¹e_i‖: in c it divides by ‖L̃⁻¹e_i‖
    const double z = Z(i, i);
    lo_c_[i] = (lo[i] - RELAX * std::max(1.0, std::abs(lo[i])) - x[i]) / z;
    up_c_[i] = (up[i] + RELAX * std::max(1.0, std::abs(up[i])) - x[i]) / z;
    scale_[i] = Linv_.col(i).norm();
    rows += std::isfinite(lo[i]) + std::isfinite(up[i]);
  }
  if (rows != bounds_rows_) {
    bounds_qp_.reset(n, rows);
    bounds_rows_ = rows;
  }
  c_.resize(n);
  const QPStatus st = bounds_qp_.solve_bounds(Linv_, c0_, lo_c_, up_c_, scale_, c_);
  if (st != QPStatus::optimal) {
    out.status = Status::failed;
    out.message = "level kept the higher levels' answer: compiled QP failed";
    return out;
  }
  if (gamma != 1.0) c_ *= gamma;
  x += Z.diagonal().cwiseProduct(c_);
  clip(x, lo, up);
  return out;
}

Step LevelSolver::w_min(Vec& x, const Mat& Z, const Vec& lo, const Vec& up,
                        const Gaps* gaps) {
  Step out;
  Wx_.noalias() = Wm_ * x;
  g_.noalias() = Z.transpose() * Wx_;
  const double gamma = freeze_(gaps, g_.norm(), Z, x, lo, up);
  if (gamma < GAMMA_SKIP) {
    out.solver = "none";
    return out;
  }
  xn_ = x;
  xn_.noalias() -= Z * g_;
  if (qp_.inside(xn_, lo, up)) {
    if (gamma == 1.0)
      x = xn_;
    else
      x += gamma * (xn_ - x);
    return out;
  }
  const int d = static_cast<int>(Z.cols());
  H_ = Mat::Identity(d, d);
  return bounded_step_(Z, x, lo, up, "tie-break: compiled QP failed", gamma);
}

LevelSolver::InequalityWork& LevelSolver::inequality_work_(int d, int mh, int m) {
  auto& slot = ineq_work_[{d, mh, m}];
  if (!slot) {
    slot = std::make_unique<InequalityWork>();
    auto& w = *slot;
    const int rows = n_ + mh + m;
    w.H = Mat::Zero(d + m, d + m);
    w.H.diagonal().head(d).setConstant(INEQUALITY_MOTION_WEIGHT);
    w.H.diagonal().tail(m).setOnes();
    w.g = Vec::Zero(d + m);
    w.B = Mat::Zero(rows, d + m);
    w.B.block(n_, d, m, m) = -Mat::Identity(m, m);
    w.xb.resize(rows);
    w.lo = Vec::Constant(rows, -std::numeric_limits<double>::infinity());
    w.up.resize(rows);
    w.z.resize(d + m);
    w.Hc = Mat::Identity(d, d);
    w.Bc.resize(rows, d);
    w.gc = Vec::Zero(d);
    w.zc.resize(d);
    w.viol.resize(m);
    w.reached.resize(m);
  }
  return *slot;
}

Step LevelSolver::inequality(const Eigen::Ref<const Mat>& G, const Eigen::Ref<const Vec>& h,
                             Vec& x, const Mat& Z, const Vec& lo, const Vec& up,
                             Eigen::Ref<Vec> h_kept, bool& moved) {
  // See subspace.LevelSolver.inequality: keep the rows where x̄ satisfies them, else
  // the least motion that makes them hold, min ‖c‖² s.t. G (x̄ + Z c) <= h, the rows
  // above and the bounds, and where none does the smallest violation
  // min ‖w‖² + ε‖c‖² s.t. G (x̄ + Z c) − w <= h.
  Step out;
  out.solver = "none";
  moved = false;
  const int m = static_cast<int>(h.size());
  const int d = static_cast<int>(Z.cols());
  const Rows* higher = qp_.rows();
  const int mh = higher ? higher->m : 0;
  InequalityWork& w = inequality_work_(d, mh, m);
  w.viol.noalias() = G * x;
  w.viol -= h;
  bool holds = true;  // any violation is pushed back: continuous in x̄ (subspace.py)
  for (int i = 0; i < m; ++i) holds = holds && w.viol[i] <= 0.0;
  h_kept = h;
  if (holds) return out;
  // rows: the bounds on x̄ + Z c, the own rows with their slack, then the higher rows
  // (last: held where x̄ is, SubspaceQP::solve)
  w.B.topLeftCorner(n_, d) = Z;
  w.xb.head(n_) = x;
  w.lo.head(n_) = lo;
  w.up.head(n_) = up;
  w.B.block(n_, 0, m, d).noalias() = G * Z;
  w.xb.segment(n_, m).noalias() = G * x;
  w.up.segment(n_, m) = h;
  if (mh) {
    w.B.block(n_ + m, 0, mh, d).noalias() = higher->G.topRows(mh) * Z;
    w.xb.tail(mh).noalias() = higher->G.topRows(mh) * x;
    w.up.tail(mh) = higher->h.head(mh);
  }
  w.Bc = w.B.leftCols(d);
  qp_.set_rows(nullptr);  // these QPs stack the rows themselves
  const bool held = qp_.solve(w.Hc, w.gc, w.Bc, w.xb, w.lo, w.up, w.zc, nullptr, nullptr, mh);
  const bool ok = held ||
                  qp_.solve(w.H, w.g, w.B, w.xb, w.lo, w.up, w.z, nullptr, nullptr, mh);
  qp_.set_rows(higher);
  out.solver = COMPILED_QP;
  if (!ok) {
    out.status = Status::failed;
    h_kept = h.cwiseMax(w.viol + h);
    return out;
  }
  if (held)
    x.noalias() += Z * w.zc;
  else
    x.noalias() += Z * w.z.head(d);
  clip(x, lo, up);
  moved = true;
  w.reached.noalias() = G * x;
  bool relaxed = false;
  for (int i = 0; i < m; ++i)
    relaxed = relaxed || w.reached[i] - h[i] > ROW_SLACK * std::max(1.0, std::abs(h[i]));
  out.status = relaxed ? Status::relaxed : Status::optimal;
  h_kept = h.cwiseMax(w.reached);
  return out;
}

}  // namespace qpik
