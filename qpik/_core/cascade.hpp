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
  // One status per group of inequality rows: optimal, relaxed or failed.
  std::vector<Status> inequality_status;
};

// A group of inequality rows G qdot <= h (the first m rows of G and h) that holds from
// level `level` down: above that level's tasks (twin of cascade.Inequality).
struct Inequality {
  int level = 0;
  const Mat* G = nullptr;
  const Vec* h = nullptr;
  int m = 0;
};

class Cascade {
 public:
  Cascade(int n, const std::vector<int>& dims, const Mat& Wm, const Mat& Z0,
          double rank_tol, double regularization, double tikhonov, bool z0_diag,
          double step_damping = 0.0);
  void solve(const std::vector<WeightedLevel>& lv, const Vec& lo, const Vec& up,
             CascadeResult& out, const std::vector<Inequality>& inequalities = {});
  // W and Z₀ replaced between steps (Hierarchy::set_weight).
  void set_weight(const Mat& Wm, const Mat& Z0, bool z0_diag);
  // Room for `rows` inequality rows in all (sized once; 0: none).
  void reserve_rows(int rows);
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
  Rows rows_;  // the inequality rows added so far in this step
  Vec h_kept_, start_;
  void inequalities_(const std::vector<Inequality>& groups, int k, const Mat& Z,
                     const Vec& lo, const Vec& up, CascadeResult& out, bool& moved);
  void set_rows_(const Rows* rows);
};

}  // namespace qpik
