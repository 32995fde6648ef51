// The compiled twin of qpik/qp.py (VelocityQP.solve_level): the chapter's problem
// min ½qdotᵀWqdot s.t. J qdot = ṗ within the bounds, in null-space form (eqs. 3-43..3-50).
#pragma once

#include <string>

#include "subspace.hpp"

namespace qpik {

constexpr double ALPHA_MIN = 1e-6;  // α below: no progress along ṗ (least squares)
constexpr double ALPHA_TOL = 1e-9;  // α above 1 − ALPHA_TOL: full speed (optimal)
constexpr double ALPHA_EPS = 1e-4;  // ε·‖x_p‖²_W of the α-QP
// An answer short of full speed with ε‖u‖² above this share may owe it to ε: the α-QP is
// solved again with ε·ALPHA_EPS_RETRY (qp.ALPHA_REG_SHARE).
constexpr double ALPHA_REG_SHARE = 1e-3;
constexpr double ALPHA_EPS_RETRY = 1e-2;
constexpr double RANGE_TOL = 1e-9;  // ṗ in range(J): ‖J x_p − ṗ‖ <= RANGE_TOL·max(1, ‖ṗ‖∞)
constexpr double ALPHA_BLEND = 1e-2;  // with step damping, a smaller α blends in least squares
constexpr double ALPHA_EPS_DAMPED = 10.0;  // ε >= ALPHA_EPS_DAMPED·λ₀²/‖J x_p‖² (qp._eps)

// The hard level's outcome: point, directions left below, status and α.
struct Level0 {
  Status status = Status::optimal;
  double alpha = 1.0;
  const char* solver = "closed form";
  const char* message = "";
};

class VelocityQP {
 public:
  // W already normalised (unit mean diagonal); Z0 = L⁻ᵀ, W = L Lᵀ.
  // step_damping: the h of singular.hpp (0: eq. 3-49 at every σ).
  VelocityQP(int n, const Mat& Wm, const Mat& Z0, double rank_tol, double regularization,
             bool z0_diag, double step_damping = 0.0);
  // Steps 1-3 of qp.py's module doc; x and Z receive the point and the null basis.
  // `start`: where the least-squares stage starts instead of clip(0) (nullptr: there).
  Level0 solve_level(const Mat& J, const Vec& p, const Vec& lo, const Vec& up, Vec& x,
                     Mat& Z, const Vec* start = nullptr);
  // The step's inequality rows (subspace.hpp's Rows), for every QP of this level.
  void set_rows(const Rows* rows);
  // W and Z₀ replaced between steps (Hierarchy::set_weight).
  void set_weight(const Mat& Wm, const Mat& Z0, bool z0_diag) {
    Z0_ = Z0;
    z0_diag_ = z0_diag;
    levels_.set_weight(Wm);
  }
  // The level's algebra (its smallest kept σ bounds the freeze of the levels below).
  LevelAlgebra& algebra() { return alg_; }

 private:
  bool scaled_(const Vec& lo, const Vec& up, double eps, double scale, bool retry,
               Level0& out, Vec& x, Mat& Z);
  void least_squares_(const Mat& J, const Vec& p, const Vec& lo, const Vec& up,
                      Level0& out, Vec& x, Mat& Z);
  void blend_(const Mat& J, const Vec& p, const Vec& lo, const Vec& up, Level0& out, Vec& x,
              Mat& Z);
  int n_;
  Mat Z0_;
  double rank_tol_, h_;
  bool z0_diag_;
  const Vec* start_point_ = nullptr;
  LevelSolver levels_;
  LevelAlgebra alg_;
  SubspaceQP qp_;
  Mat B_, Q_, H_, C_, Zs_;
  Vec coef_, xp_, res_, g_, z_, zs_, lb_, ub_, zero_, start_, Jx_, gain_, xs_;
};

}  // namespace qpik
