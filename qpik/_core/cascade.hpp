// The compiled twin of qpik/cascade.py: the QP cascade of strict priorities, the joint
// bounds at every level, each level in the null space of the levels above it.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "nullspace.hpp"
#include "velocity_qp.hpp"

namespace qpik {

struct CascadeResult {
  Vec x;
  Status status = Status::optimal;
  double alpha = 1.0;
  const char* solver = "closed form";
  std::string message;
  std::vector<Status> level_status;
};

class Cascade {
 public:
  Cascade(int n, const std::vector<int>& dims, const Mat& Wm, const Mat& Z0,
          double rank_tol, double regularization, double tikhonov, bool z0_diag,
          double step_damping = 0.0);
  void solve(const std::vector<WeightedLevel>& lv, const Vec& lo, const Vec& up,
             CascadeResult& out);
  // One least-squares solver per level (and one more for the tie-break); the closed-form
  // certificate uses them too.
  std::vector<std::unique_ptr<LevelSolver>>& levels() { return levels_; }

 private:
  int n_;
  bool hard0_, tie_break_, z0_diag_;
  std::vector<Mat> Z_;  // Z_[k]: what the levels above k leave free
  std::vector<std::unique_ptr<LevelSolver>> levels_;
  std::unique_ptr<VelocityQP> vqp_;
  Gaps gaps_;  // the levels solved so far (singular.freeze)
};

}  // namespace qpik
