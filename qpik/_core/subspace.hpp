// The compiled twin of qpik/subspace.py: one priority level at a time, in the null
// space of the levels above it (x = x̄ + Z c, Z W-orthonormal).
//
// The reference reads everything off the SVD A = J Z = U S Vᵀ. An SVD of a 6 x 7 matrix
// costs ~8 µs here, so LevelAlgebra proves the rank another way and takes the cheapest
// factorisation that is accurate for the level at hand:
//  - Cholesky of the smaller Gram matrix G (AAᵀ or AᵀA) when σ_min² >= 1/‖L⁻¹‖²_F proves
//    σ_min² >= GRAM_MIN·‖A‖²_F: the condition number is then below ~1/√GRAM_MIN, the
//    normal equations lose less than 1e-10, and σ_min is far above the rank threshold
//    τ = rank_tol·‖A‖_F (the rounding of G cannot flip that proof); for a tall A down to
//    GRAM_REFINED_MIN, always with one step of iterative refinement;
//  - else a Householder QR of A (or Aᵀ), as backward stable as the SVD, when
//    σ_min(A) = σ_min(R) >= 1/‖R⁻¹‖_F > τ;
//  - else (a level at or near a singularity) the SVD, with the reference's rank rule.
// On the first two paths the reference's rank is min(m, d). Results do not depend on
// the basis chosen for a subspace. The step damping of singular.hpp acts only below a σ
// floor that the caller passes in: the fast paths prove every σ above it, so that only
// the SVD path, with the exact σ, ever damps.
#pragma once

#include <map>
#include <memory>
#include <vector>
#include <string>
#include <tuple>
#include <utility>

#include <Eigen/Dense>

#include "dual_qp.hpp"
#include "singular.hpp"
#include "small_llt.hpp"

namespace qpik {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

class LevelAlgebra {
 public:
  // Analyse A (m x d). The fast path additionally requires every σ > sigma_floor and
  // every σ > relative_floor·‖A‖_F (the damping thresholds).
  void compute(const Eigen::Ref<const Mat>& A, double rank_tol, double sigma_floor = 0.0,
               double relative_floor = 0.0);
  void compute(const Eigen::Ref<const Mat>& A, double rank_tol, const FilterFloor& f,
               double sigma_floor = 0.0) {
    compute(A, rank_tol, std::max(sigma_floor, f.absolute), f.relative);
  }

  int rank() const { return rank_; }
  // A = J Z found zero but for rounding (projected_zero): rank 0 from here on; at a
  // singular point of the level's rows (singular_point) its smallest σ counts as 0 for
  // the freeze of the levels below (Gaps). compute() clears both.
  void set_zero(bool at_singular_point) {
    rank_ = 0;
    mode_ = Mode::cholesky;
    sigma_min_ = lb_ = 0.0;
    singular_point_ = at_singular_point;
  }
  bool at_singular_point() const { return singular_point_; }
  double fro2() const { return fro2_; }
  // Smallest kept singular value; only meaningful when !fast().
  double sigma_min_kept() const { return sigma_min_; }
  bool fast() const { return mode_ != Mode::svd; }
  // A proven lower bound of the smallest kept σ (exact on the SVD path).
  double sigma_lower_bound() const { return lb_; }
  // The smallest kept σ, exactly (an SVD on demand on the fast paths).
  double sigma_min_exact();
  // Whether the smallest kept σ is below s: on the Cholesky path two factorisations of
  // G − (s² ± margin)I bracket σ_min², on the QR path min |Rᵢᵢ| >= σ_min bounds it from
  // above; the SVD only where neither decides (twin of `s[-1] < s` in the reference).
  // A Cholesky proof that σ_min > s raises sigma_lower_bound() to s.
  bool sigma_min_below(double s);
  // Every singular value, min(m, d) of them (SVD path only).
  const Vec& singular_values() const { return svd_solver_.singularValues(); }
  // c = V_k diag(gain) U_kᵀ y, k = gain.size() (SVD path only).
  void gain_apply(const Eigen::Ref<const Vec>& y, const Vec& gain, Eigen::Ref<Vec> c);

  // c = V_r diag(s/(s² + λ²)) U_rᵀ y (the regularised pseudo-inverse; λ² = 0: A⁺y).
  void pinv_apply(const Eigen::Ref<const Vec>& y, double lam2, Eigen::Ref<Vec> c);
  // Orthonormal basis of the null space of A (the reference's V₀), d x (d − rank).
  void null_basis(Mat& Q);
  // A_r w for the rank-truncated A (= A on the fast path).
  void truncated_apply(const Eigen::Ref<const Vec>& w, Eigen::Ref<Vec> out);
  // The SVD (computed on demand: the bounded path of a rank-deficient level needs the
  // reference's rotated coordinates, in which the null-space gradient is exactly zero).
  const Eigen::JacobiSVD<Mat>& svd();
  // On the QR path of a tall A (m >= d): R⁻¹, and Qᵀy restricted to its first d entries.
  bool tall_qr() const { return mode_ == Mode::qr && !row_form_; }
  bool tall_cholesky() const { return mode_ == Mode::cholesky && !row_form_ && rank_ > 0; }
  // Whether the tall Cholesky path corrects its normal equations (always: it is cheap).
  bool refined() const { return refine_; }
  // The Cholesky factor of G + λ²I (tall Cholesky path), made here if the last
  // pinv_apply did not make it for this λ².
  const Eigen::LLT<Mat>& damped_llt(double lam2);
  const Mat& Rinv() const { return Rinv_; }
  const Mat& gram() const { return G_; }
  void q_transpose_apply(const Eigen::Ref<const Vec>& y, Eigen::Ref<Vec> out);

 private:
  enum class Mode { cholesky, qr, svd };
  bool cholesky_(double tau);
  void factor_gram_();
  bool qr_(double tau);
  void svd_(double rank_tol);
  // R̃ with R̃ᵀR̃ = RᵀR + λ²I, from a QR of [R; λI] (backward stable, no Gram matrix).
  const Mat& damped_factor_(double lam2);

  int m_ = 0, d_ = 0, rank_ = 0;
  double fro2_ = 0.0, sigma_min_ = 0.0, lam2_ = -1.0, lb_ = 0.0;
  Mode mode_ = Mode::svd;
  bool row_form_ = false, have_svd_ = false, refine_ = false, gram_factored_ = false;
  bool singular_point_ = false;
  Mat A_, G_, Gl_, Gt_, X_, P_, R_, Rinv_, S_, Rt_;
  SmallLLT llt_, llt_damped_, llt_test_;
  Eigen::HouseholderQR<Mat> qr_solver_, qr2_;
  Eigen::JacobiSVD<Mat> svd_solver_;
  Vec t_, u_, e_;
};

// ρ of a least-squares level's step damping (twin of singular.curved_damping):
// ω·β·ρ̂, β = max(0, 1 − σ̂_min²/σ₀²), σ₀ = 2√ρ̂, ρ̂ = h‖r̂‖, over its curved rows
// Â = A_c/√ω; 0 where idle (proven by a factorisation: no SVD unless in the band).
class CurvedDamping {
 public:
  // A, r: the level's (weighted) rows and request; rows: the curved ones (nullptr: all),
  // omega: their largest weight; alg: A's algebra, computed (used when rows is nullptr).
  double compute(const Mat& A, const Vec& r, const std::vector<int>* rows, double omega,
                 double h, double rank_tol, LevelAlgebra& alg);

 private:
  LevelAlgebra alg_c_;
  Mat Ac_;
  Vec rc_;
};

// Relaxation of the bound rows against degenerate vertices (twin of subspace.RELAX).
constexpr double RELAX = 1e-12;
// Weight of a least-squares level's null-space block (twin of subspace.NULL_WEIGHT).
constexpr double NULL_WEIGHT = 1e-6;
// σ_min² / ‖A‖²_F above which a level is solved from its Gram matrix (see LevelAlgebra).
constexpr double GRAM_MIN = 1e-5;
// ... and above which a tall level still is, with one step of iterative refinement whose
// residual is computed with A itself (corrected semi-normal equations).
constexpr double GRAM_REFINED_MIN = 1e-12;

// An inequality row holds when G x <= h + ROW_SLACK·max(1, |h|) (twin of subspace.ROW_SLACK).
constexpr double ROW_SLACK = 1e-9;
// A = J Z is zero but for rounding where ‖A‖_F <= PROJECTED_ZERO·‖J‖_F·‖Z‖_F, and a
// level's request r is met where ‖r‖ <= REQUEST_MET_TOL·max(1, ‖ṗ‖∞) (twins of
// subspace.PROJECTED_ZERO and subspace.REQUEST_MET_TOL; subspace.singular_point).
constexpr double PROJECTED_ZERO = 1e-12;
constexpr double REQUEST_MET_TOL = 1e-9;
inline bool projected_zero(double fro2, const Mat& J, const Mat& Z) {
  return fro2 <= PROJECTED_ZERO * PROJECTED_ZERO * J.squaredNorm() * Z.squaredNorm();
}
// On the curved rows `rows` (nullptr: every row).
inline bool singular_point(const Mat& J, const Vec& r, const Vec& p,
                           const std::vector<int>* rows) {
  bool moves = false;
  double r2 = 0.0, scale = 1.0;
  const auto take = [&](Eigen::Index i) {
    moves = moves || (J.row(i).array() != 0.0).any();
    r2 += r[i] * r[i];
    scale = std::max(scale, std::abs(p[i]));
  };
  if (rows)
    for (const int i : *rows) take(i);
  else
    for (Eigen::Index i = 0; i < J.rows(); ++i) take(i);
  return moves && std::sqrt(r2) > REQUEST_MET_TOL * scale;
}
// Weight of the joint motion against the rows' violation (subspace.INEQUALITY_MOTION_WEIGHT).
constexpr double INEQUALITY_MOTION_WEIGHT = 1e-6;

// Inequality rows G x <= h that hold at every QP of the step from where they were added
// (collision avoidance): the first m rows of G and h, in buffers sized once.
struct Rows {
  Mat G;
  Vec h;
  int m = 0;
};

// min ½cᵀHc + gᵀc  s.t.  lo − x̄ <= B c <= up − x̄  (one-sided rows for the solver, one
// pair per row of B), the inequality rows G (x̄ + B c) <= h of `rows` when set, and
// optional variable bounds; one solver per size, created on first use.
class SubspaceQP {
 public:
  explicit SubspaceQP(int n) : n_(n) {}
  // Returns false when the QP has no solution or the solver's cap is hit; status() says why.
  // The last `inequality_rows` rows of B, and the rows of `rows`, are inequality rows,
  // held where x̄ is if it violates them a little (`hold`: x̄ is the cascade's point, not
  // an origin of the QP's own as the α-QP's 0).
  bool solve(const Mat& H, const Vec& g, const Mat& B, const Vec& xbar, const Vec& lo,
             const Vec& up, Vec& c, const Vec* lb = nullptr, const Vec* ub = nullptr,
             int inequality_rows = 0, bool hold = true);
  const char* status() const { return status_; }
  // Rows active at the last solve's answer.
  int active() const { return active_; }
  // The step's inequality rows (nullptr or m = 0: none); sizes the buffers once.
  void set_rows(const Rows* rows);
  const Rows* rows() const { return rows_; }
  // x within the bounds and the inequality rows.
  bool inside(const Vec& x, const Vec& lo, const Vec& up) const;

 private:
  struct Work {
    DualActiveSetQP qp;
    Mat CI;
    Vec ci0, x;
  };
  Work& work_(int d, int rows);
  int n_;
  Vec norm_;
  Mat GB_;
  Vec Gx_;
  const Rows* rows_ = nullptr;
  std::map<std::pair<int, int>, std::unique_ptr<Work>> work_map_;
  const char* status_ = "";
  int active_ = 0;
};

// G = AᵀA, the Gram matrix of A's columns, as dot products of contiguous columns (its
// lower half, mirrored: exactly symmetric). For the small matrices of a step this is 5-10x
// faster than Eigen's rank update or product, whose blocked kernels pack their operands.
inline void gram_of_columns(const Mat& A, Mat& G) {
  const Eigen::Index d = A.cols();
  G.resize(d, d);
  for (Eigen::Index j = 0; j < d; ++j)
    for (Eigen::Index i = j; i < d; ++i) G(i, j) = G(j, i) = A.col(i).dot(A.col(j));
}

// X = L⁻¹ diag(dg) for the lower triangle L of `lower`: column j by forward substitution
// from row j on (the rows above it are zero), a third of a general triangular solve's
// work and no packing.
inline void lower_solve_diagonal(const Mat& lower, const Eigen::Ref<const Vec>& dg, Mat& X) {
  const Eigen::Index n = lower.rows();
  X.setZero(n, n);
  for (Eigen::Index j = 0; j < n; ++j) {
    X(j, j) = dg[j] / lower(j, j);
    for (Eigen::Index i = j + 1; i < n; ++i)
      X(i, j) = -lower.row(i).segment(j, i - j).dot(X.col(j).segment(j, i - j)) / lower(i, i);
  }
}

// Products with a basis Z that may be the diagonal full space Z₀ = W^(-1/2) of a diagonal W
// (`diag`): then no matrix product is formed.
inline void mul_right(const Mat& J, const Mat& Z, bool diag, Mat& out) {
  if (diag)
    out.noalias() = J * Z.diagonal().asDiagonal();
  else
    out.noalias() = J * Z;
}
inline void mul_left(const Mat& Z, const Mat& Q, bool diag, Mat& out) {
  if (diag)
    out.noalias() = Z.diagonal().asDiagonal() * Q;
  else
    out.noalias() = Z * Q;
}
template <class V, class Out>
inline void add_mul(const Mat& Z, const V& c, bool diag, Out& x) {
  if (diag)
    x += Z.diagonal().cwiseProduct(c);
  else
    x.noalias() += Z * c;
}
template <class V, class Out>
inline void mul_transpose(const Mat& Z, const V& v, bool diag, Out& out) {
  if (diag)
    out = Z.diagonal().cwiseProduct(v);
  else
    out.noalias() = Z.transpose() * v;
}

// singular: the request was damped along near-singular directions (singular.hpp).
// relaxed: inequality rows held only at the smallest violation the levels above allow.
enum class Status { optimal, scaled, least_squares, failed, singular, relaxed };
const char* status_name(Status s);

// A level's outcome: the new point, the directions left for the levels below, and
// whether its QP was solved (optimal) or the level kept x̄ (failed).
struct Step {
  Status status = Status::optimal;
  const char* solver = "closed form";
  const char* message = "";
};

// The smallest kept singular values of the levels above one level, for freeze(): proven
// lower bounds, the exact value computed only where a bound is too low to decide.
class Gaps {
 public:
  explicit Gaps(std::size_t capacity = 0) { v_.reserve(capacity); }
  void clear() { v_.clear(); }
  // A level with rank > 0 (its algebra stays valid until the step ends).
  void add(LevelAlgebra& a) {
    if (a.rank() > 0 || a.at_singular_point()) v_.push_back(&a);
  }
  bool empty() const { return v_.empty(); }
  // γ of singular.freeze for the smallest kept σ times bg (0 <= bg <= 1).
  double freeze(double bg, double request_norm, double h) const;

 private:
  std::vector<LevelAlgebra*> v_;
};

// σ_min of the rows of Z of the joints at a bound at x, 1 when none is (twin of
// singular.bound_gap); one buffer per shape, kept.
class BoundGap {
 public:
  double operator()(const Mat& Z, const Vec& x, const Vec& lo, const Vec& up);

 private:
  struct Work {
    Mat M;
    Eigen::JacobiSVD<Mat> svd;
  };
  std::vector<int> at_;
  std::map<std::pair<int, int>, std::unique_ptr<Work>> work_;
};

// The two kinds of step the cascade takes (twin of subspace.LevelSolver). One instance
// per level, so that every buffer keeps its size from step to step. step_damping is the
// h of singular.hpp (0 when tikhonov > 0: that damping is then the only one).
class LevelSolver {
 public:
  LevelSolver(int n, const Mat& Wm, double regularization, double rank_tol, double tikhonov,
              double step_damping = 0.0);
  double rank_tol() const { return rank_tol_; }
  double step_damping() const { return h_; }
  const Mat& Wm() const { return Wm_; }
  // W replaced between steps (same size: no allocation), as Hierarchy::set_weight.
  void set_weight(const Mat& Wm) { Wm_ = Wm; }

  // The step without bounds: x_new = x̄ + B c, Znext = what is left below. Returns false
  // when A = J Z is zero (nothing moves; x_new = x̄, Znext = Z). Afterwards damped()
  // says whether the request was damped, r_norm() is ‖ṗ − J x̄‖ and algebra() holds A's.
  // `curved`: the level's rows whose step damping acts (CurvedDamping; nullptr: all),
  // `omega` their largest weight.
  // `rho_min`: a ρ found for the joints the bounds leave free (least_squares); the
  // larger of the two is paid.
  // `step` false: only the algebra, the residual and Znext (x_new is not computed).
  bool unconstrained(const Mat& J, const Vec& p, const Vec& x, const Mat& Z, Vec& x_new,
                     Mat& Znext, bool z_diag = false, const std::vector<int>* curved = nullptr,
                     double omega = 1.0, double rho_min = 0.0, bool step = true);
  bool damped() const { return damped_; }
  double r_norm() const { return r_norm_; }
  LevelAlgebra& algebra() { return alg_; }
  // min ‖J x − ṗ‖² over x̄ + Z c within the bounds; x is updated in place, Znext receives
  // the directions left for the levels below; the step is shortened near the
  // singularities of the levels above (`gaps`, singular.freeze).
  Step least_squares(const Mat& J, const Vec& p, Vec& x, const Mat& Z, Mat& Znext,
                     const Vec& lo, const Vec& up, bool z_diag = false,
                     const Gaps* gaps = nullptr, const std::vector<int>* curved = nullptr,
                     double omega = 1.0);
  // The W-smallest point of x̄ + Z c within the bounds; x updated in place.
  Step w_min(Vec& x, const Mat& Z, const Vec& lo, const Vec& up, const Gaps* gaps = nullptr);
  // Make the rows G x <= h (m of them) hold from here down as well as the levels above,
  // their rows (this solver's `rows`) and the bounds allow (subspace.LevelSolver
  // .inequality): x moves within x̄ + Z c where they do not hold at x̄ (moved = true),
  // h_kept receives the right-hand side kept from now on (h, or the violation reached).
  Step inequality(const Eigen::Ref<const Mat>& G, const Eigen::Ref<const Vec>& h, Vec& x,
                  const Mat& Z, const Vec& lo, const Vec& up, Eigen::Ref<Vec> h_kept,
                  bool& moved);
  void set_rows(const Rows* rows) { qp_.set_rows(rows); }
  const SubspaceQP& qp() const { return qp_; }

 private:
  Step bounded_step_(const Mat& B, Vec& x, const Vec& lo, const Vec& up, const char* failure,
                     double gamma);
  // The tall level's bounded step where the bounds are its only rows on a diagonal basis
  // (the first level of a diagonal W): the QP in c itself (x = x̄ + Z c, H = L̃L̃ᵀ from
  // `f`), solved by DualActiveSetQP::solve_bounds on the bounds' rows, each scaled to the
  // unit rows of the form in w = L̃ᵀc (the same QP and iterates, no row matrix built).
  Step bounds_step_(const Eigen::LLT<Mat>& f, Vec& x, const Mat& Z, const Vec& lo,
                    const Vec& up, double gamma);
  double freeze_(const Gaps* gaps, double request_norm, const Mat& Z, const Vec& x,
                 const Vec& lo, const Vec& up);
  // ρ of the level's rows with each joint's column scaled by its room_share (the step
  // x̄ → xn_ leaves the bounds), twin of the check in subspace.LevelSolver.least_squares.
  double free_damping_(const Mat& J, const Vec& x, const Mat& Z, const Vec& lo,
                       const Vec& up, const std::vector<int>* curved, double omega);
  int n_;
  Mat Wm_;
  double regularization_, rank_tol_, tikhonov_, h_;
  bool damped_ = false;
  // Whether bounds held the last step's answer (least_squares then goes to the QP, which
  // starts from the unconstrained step itself, where no damping needs that step first).
  bool bounded_last_ = false;
  double r_norm_ = 0.0, rho_ = 0.0;
  SubspaceQP qp_;
  LevelAlgebra alg_;
  CurvedDamping curved_, free_curved_;
  LevelAlgebra alg_free_;
  BoundGap bound_gap_;
  // The inequality stage's QP, one set of buffers per (d, higher rows, own rows).
  struct InequalityWork {
    Mat H, B;    // the smallest violation's QP (motion c, slack w)
    Mat Hc, Bc;  // the least motion's QP, rows held exactly (motion c only)
    Vec g, gc, xb, lo, up, z, zc, viol, reached;
  };
  InequalityWork& inequality_work_(int d, int mh, int m);
  std::map<std::tuple<int, int, int>, std::unique_ptr<InequalityWork>> ineq_work_;
  Vec r_, w_, y_, c_, xn_, g_, Wx_, gain_, share_;
  // bounds_step_'s solver and buffers (sized on first use)
  DualActiveSetQP bounds_qp_;
  int bounds_rows_ = -1;
  Mat Linv_;
  Vec c0_, lo_c_, up_c_, scale_, ones_;
  Mat A_, Q_, H_, B_, Bt_, SZ_, A_free_;
};

bool inside(const Vec& x, const Vec& lo, const Vec& up);
void clip(Vec& x, const Vec& lo, const Vec& up);

}  // namespace qpik
