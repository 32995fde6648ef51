// The compiled twin of qpik/hierarchy.py: strict priorities by the QP cascade (with its
// closed-form optimality certificate) or by the damped null-space closed form.
#pragma once

#include <string>
#include <vector>

#include "cascade.hpp"

namespace qpik {

struct HierarchyParams {
  bool nullspace = false;  // method: "nullspace" (else "qp")
  double damping = 1e-2, threshold = 1e-3, regularization = 1e-10, rank_tol = 1e-9,
         tikhonov = 0.0;
  double step_damping = 0.0;  // h = dt·κ of singular.hpp (off when tikhonov > 0)
};

struct HierarchyResult {
  Vec qdot;
  Status status = Status::optimal;
  double alpha = 1.0;
  std::vector<double> residuals;
  const char* solver = "closed form";
  const char* method_used = "qp";
  std::string message;
  std::vector<Status> level_status;
  std::vector<Status> inequality_status;
};

class Hierarchy {
 public:
  // W: n x n (already validated); it is normalised here as in the reference.
  Hierarchy(int n, const std::vector<int>& dims, const Mat& W, const HierarchyParams& p);
  // lv: (J, ṗ) per level; w: row weights per level (empty: none). Residuals unweighted.
  // inequalities: groups of rows G qdot <= h held from their level down (the cascade
  // decides: no closed form knows them); reserve_rows() first.
  void solve(const std::vector<WeightedLevel>& lv, const std::vector<Vec>& w, const Vec& lo,
             const Vec& up, HierarchyResult& out,
             const std::vector<Inequality>& inequalities = {});
  void reserve_rows(int rows) { cascade_.reserve_rows(rows); }
  // Level k's rows whose step damping acts (CurvedDamping), all by default; `all`: every
  // row, else the indices in `rows` (hierarchy.Hierarchy's `curved`).
  void set_curved(std::size_t k, bool all, const std::vector<int>& rows);
  // Replace W (n x n, symmetric positive definite, validated by the caller) between
  // solves, normalised as in the constructor: W = M(q) at every step (the kinetic-energy
  // metric of eq. 3-43; hierarchy.Hierarchy.set_weight). No allocation after the first.
  void set_weight(const Mat& W);
  bool bounds_were_active() const { return bounds_were_active_; }
  const Mat& W() const { return Wm_; }

 private:
  void finish_(const std::vector<WeightedLevel>& lv, HierarchyResult& out);
  // The cascade's answer (cres_) into out, with the residuals.
  void take_cascade_(const std::vector<WeightedLevel>& lv, HierarchyResult& out);
  bool met_(double residual, const Vec& p) const;
  int n_;
  std::vector<int> dims_;
  HierarchyParams p_;
  bool hard0_;
  Mat Wm_, Z0_;
  Eigen::LLT<Mat> w_llt_;  // (set_weight's factor of W, sized once)
  Cascade cascade_;
  ClosedForms closed_;
  std::vector<WeightedLevel> weighted_;
  std::vector<Vec> sqrt_w_, res_;
  std::vector<std::vector<int>> curved_;
  std::vector<char> all_curved_;
  CascadeResult cres_;
  bool bounds_were_active_ = false;
  Vec x_;
};

// Z₀ = L⁻ᵀ with W = L Lᵀ (twin of subspace.full_space).
Mat full_space(const Mat& W);
// W / (tr W / n): only W's shape matters.
Mat normalised(const Mat& W);

}  // namespace qpik
