// The compiled step's QP solver: the dual active-set method of Goldfarb and Idnani for a
// strictly convex QP with inequality rows,
//
//     min ½xᵀHx + gᵀx   s.t.   C x + c0 >= 0,
//
// (D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly convex
// quadratic programs", Mathematical Programming 27, 1983). It starts at the unconstrained
// minimum −H⁻¹g and adds the most violated row at a time, keeping the multipliers of the
// active rows non-negative, so every iterate is optimal for the rows taken so far and the
// objective rises monotonically. The factors are J = L⁻ᵀQ (H = LLᵀ) and the upper
// triangular R with Jᵀ N = [R; 0], N the active rows' normals; a row joins or leaves by
// Givens rotations (the paper's numerically stable updates).
//
// Written for qpik because the library it replaces (eiquadprog 1.3.2, the same method)
// can loop forever: when a row it adds turns out linearly dependent on the active ones, it
// excludes the row but keeps the violation it searched against, picks the same row again
// and never reaches its iteration counter (the tiago IK of issue 28 hung there). Here
// (a) a row whose normal is numerically in the span of the active ones (‖d₂‖ <=
// DEPENDENT_TOL·‖d‖, in the metric of H) takes a dual step only, as the paper does for
// exactly dependent rows, so adding a row never fails; (b) every pass of every loop counts
// against one iteration cap, so each solve is bounded whatever the problem.
#pragma once

#include <Eigen/Dense>

namespace qpik {

// The name the step's results give for a QP solved here (Solution.solver).
constexpr const char* COMPILED_QP = "goldfarb-idnani";

enum class QPStatus { optimal, infeasible, max_iterations, not_convex, non_finite };
const char* qp_status_name(QPStatus s);

class DualActiveSetQP {
 public:
  using Mat = Eigen::MatrixXd;
  using Vec = Eigen::VectorXd;

  // A row is violated when C_i x + c0_i < −VIOLATION_TOL·max(1, |c0_i|): the rows have
  // unit norm where qpik builds them, and their bounds are relaxed by RELAX = 1e-12 of
  // the same scale (subspace.hpp), so a row left violated below this still holds its
  // unrelaxed bound. Smaller, round-off violations at degenerate vertices are chased.
  static constexpr double VIOLATION_TOL = 1e-13;
  // A row whose normal's component outside the active rows' span is below this share of
  // its norm (in H's metric) is dependent on them (see the header comment).
  static constexpr double DEPENDENT_TOL = 1e-12;

  // Sizes every buffer for n variables and m rows; solve() then allocates nothing.
  void reset(int n, int m);
  // The iteration cap of solve(); by default 10(n + m) + 10 passes (each adds, drops or
  // steps once: a vertex of a QP of this size is reached in far fewer).
  void set_max_iterations(int k) { max_iter_ = k; }
  int max_iterations() const { return max_iter_; }
  // Solves the QP; x is the minimiser on optimal, the last iterate otherwise.
  QPStatus solve(const Mat& H, const Vec& g, const Mat& C, const Vec& c0, Vec& x);
  // The same method with bounds for its only rows, lo <= x <= up (an infinite entry is
  // no row; reset(n, m) with m the finite ones), each row x_i >= lo_i or −x_i >= −up_i
  // divided by scale_i (> 0: unit rows in the metric of H, as the caller's rows are).
  // H comes as L⁻¹ (H = LLᵀ; the start J = L⁻ᵀ) and x0 = −H⁻¹g, which the caller has
  // from its own factorisation: no row matrix, and a row's Jᵀn and slack are a row of J
  // and a subtraction. The iterates are those of solve() on the same rows.
  QPStatus solve_bounds(const Mat& Linv, const Vec& x0, const Vec& lo, const Vec& up,
                        const Vec& scale, Vec& x);
  int iterations() const { return iter_; }
  int active_size() const { return q_; }

 private:
  // The method on rows that give their slacks and Jᵀn (dual_qp.cpp: general and bounds);
  // J_ and x hold the unconstrained start.
  template <class Rows>
  QPStatus run_(const Rows& rows, Vec& x);
  void add_(int p);   // appends row p to the active set, with d_ = Jᵀn_p
  void drop_(int k);  // removes the k-th active row
  static void givens_(double a, double b, double& c, double& s, double& h);
  // Exactly the identity (the cascade's well-conditioned coordinates): no factorisation.
  static bool is_identity_(const Mat& H);

  int n_ = 0, m_ = 0, q_ = 0, iter_ = 0, max_iter_ = 10;
  Eigen::LLT<Mat> llt_;
  Mat J_, R_;
  Vec s_, u_, r_, z_, d_;
  Eigen::VectorXi active_, is_active_;  // active_[k]: row of the k-th active constraint
  // solve_bounds' rows: the coordinate, ±1/scale and the bound of each
  Eigen::VectorXi bound_var_;
  Vec bound_coef_, bound_b_;
};

}  // namespace qpik
