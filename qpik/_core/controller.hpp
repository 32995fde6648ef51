// The compiled twin of qpik/controller.py: robot + prioritised tasks + joint limits, one
// control step: kinematics once, every task's rows into its level's buffers, the bounds,
// the hierarchy. Infeasible targets and solver failures are statuses, never exceptions.
#pragma once

#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "collision.hpp"
#include "hierarchy.hpp"
#include "support.hpp"
#include "tasks.hpp"

namespace qpik {

struct ControllerLimits {
  bool enabled = true;
  // q_min, q_max per velocity coordinate (±inf: none; qpik.Robot.tangent_q_min).
  Vec q_min, q_max, v_max, accel_max;  // accel_max empty: no acceleration bound
  double gain = 0.5, margin = 0.0;
};

// Whether a blocked level still makes progress (twin of qpik/progress.py).
constexpr double STALL_WINDOW = 0.25;
constexpr double STALL_PROGRESS = 1e-3;
constexpr double BLOCKED_SHARE = 0.1;
// The closing step of a closed mechanism (twin of qpik/closure.py): its residual's
// target (m, rad) and its cap of Gauss–Newton steps.
constexpr double CLOSE_TOL = 1e-10;
constexpr int CLOSE_ITERATIONS = 4;
// λ² of its step, relative to the largest diagonal entry of J_pᵀJ_p (dependent rows).
constexpr double CLOSE_DAMPING = 1e-12;
class StallMonitor {
 public:
  void resize(std::size_t n_levels);
  void reset();
  // Per level: its status, its rows (J, ṗ) and row weights (empty: none); x is the
  // hierarchy's answer. ‖ṗ‖ and ‖J x‖ in the row weights (progress.level_norms).
  void update(double t, const std::vector<Status>& level_status,
              const std::vector<WeightedLevel>& levels, const std::vector<Vec>& weights,
              const Vec& x);
  const std::vector<bool>& stalled() const { return stalled_; }

 private:
  std::vector<double> ref_, since_;
  std::vector<bool> stalled_;
  std::vector<Vec> jx_;  // J x per level, sized once
  double last_t_ = -std::numeric_limits<double>::infinity();
};

struct Timing {
  double kinematics = 0, tasks = 0, solve = 0, total = 0;  // seconds
};

// A copy of one solve's outcome, taken when a Python Solution must outlive the next
// solve (qpik/solution.py): the same accessors as the Controller's.
struct ResultSnapshot {
  HierarchyResult result_;
  Timing timing_;
  Vec lower_, upper_, qddot_, tau_;
  std::vector<bool> stalled_;
  double min_distance_ = std::numeric_limits<double>::infinity();
  int min_group_ = -1, min_pair_ = -1;
  long solves_ = 0;
  Vec closure_residual_;
  const HierarchyResult& result() const { return result_; }
  const Timing& timing() const { return timing_; }
  const Vec& lower() const { return lower_; }
  const Vec& upper() const { return upper_; }
  const Vec& qddot() const { return qddot_; }
  const Vec& tau() const { return tau_; }
  const std::vector<bool>& stalled() const { return stalled_; }
  const Vec& closure_residual() const { return closure_residual_; }
  double min_distance() const { return min_distance_; }
  int min_group() const { return min_group_; }
  int min_pair() const { return min_pair_; }
  long solves() const { return solves_; }
};

class Controller {
 public:
  Controller(std::shared_ptr<Robot> robot, double dt, const Mat& W, const HierarchyParams& p,
             const ControllerLimits& limits);
  // Tasks in the order of the Python controller's entries; `level` is the index of the
  // task's priority among the distinct priorities. Returns the task's index.
  int add(std::unique_ptr<Task> task, int level, double weight);
  Task& task(int i) { return *entries_[static_cast<std::size_t>(i)].task; }
  // A collision-avoidance group (before finalize).
  void add_collision(std::unique_ptr<CollisionGroup> group);
  CollisionGroup& collision(int g) { return *collisions_.at(static_cast<std::size_t>(g)); }
  // A support polygon (before finalize); its rows come before the collision groups'.
  void add_support(std::unique_ptr<SupportPolygon> support);
  SupportPolygon& support(int g) { return *supports_.at(static_cast<std::size_t>(g)); }
  // The nearest pair of the last solve over every group: distance (inf: no group),
  // group and pair index (-1: none).
  double min_distance() const { return min_distance_; }
  int min_group() const { return min_group_; }
  int min_pair() const { return min_pair_; }
  // Allocate the level buffers and the hierarchy (after the last add).
  void finalize();

  const Vec& solve(const Eigen::Ref<const Vec>& q, double t);
  void step(const Eigen::Ref<const Vec>& q, double t, Eigen::Ref<Vec> q_next);

  // A closed mechanism (qpik/closure.py): its loop closures (tasks of kind "closure",
  // held apart from the levels) and its passive velocity coordinates, before finalize.
  // Then step() closes the integrated configuration: at most CLOSE_ITERATIONS
  // Gauss–Newton steps of the passive coordinates on the stacked residual, to CLOSE_TOL;
  // solve() records the residual at q (closure_residual()).
  void add_closing(std::unique_ptr<Task> closure);
  void set_passive(const std::vector<int>& passive);
  const Vec& closure_residual() const { return closure_residual_; }

  // The acceleration level (qpik/acceleration.py), set before finalize: the hierarchy
  // in q̈ with τ = M q̈ + h, |τ| <= tau_max as rows above every level (empty: none), its
  // tie-break about the braking q̈₀ = −null_damping·v.
  void set_acceleration(const Vec& tau_max, double null_damping);
  bool acceleration() const { return acceleration_; }
  // W = M(q) at every step, at either level (W="inertia": the kinetic-energy metric of
  // eq. 3-43), in place of the constructor's W.
  void set_inertia_weight();
  bool inertia_weight() const { return inertia_weight_; }
  // q̈ at (q, v); result().qdot is then the next velocity v + q̈ dt.
  const Vec& solve_acceleration(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v,
                                double t);
  // solve_acceleration, then v_next = v + q̈ dt and q_next = q ⊕ v_next dt.
  void step_acceleration(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v,
                         double t, Eigen::Ref<Vec> q_next, Eigen::Ref<Vec> v_next);
  const Vec& qddot() const { return qddot_; }
  const Vec& tau() const { return tau_; }

  const HierarchyResult& result() const { return result_; }
  const Vec& lower() const { return lo_; }
  const Vec& upper() const { return up_; }
  const Timing& timing() const { return timing_; }
  const Mat& level_jacobian(int k) const { return levels_[static_cast<std::size_t>(k)].J; }
  const Vec& level_pdot(int k) const { return levels_[static_cast<std::size_t>(k)].p; }
  int n_levels() const { return static_cast<int>(levels_.size()); }
  const Robot& robot() const { return *robot_; }
  double dt() const { return dt_; }
  // Number of solves so far (the Python layer rebuilds its Solution when it changes).
  long solves() const { return solves_; }
  // Per level, whether it is stalled (qpik/progress.py); reset_progress() forgets.
  const std::vector<bool>& stalled() const { return monitor_.stalled(); }
  // The last solve's outcome, copied (not in the control step: a Python result that is
  // kept past the next solve asks for it).
  ResultSnapshot snapshot() const {
    return {result_, timing_, lo_, up_, qddot_, tau_, monitor_.stalled(), min_distance_,
            min_group_, min_pair_, solves_, closure_residual_};
  }
  void reset_progress() { monitor_.reset(); }

 private:
  struct Entry {
    std::unique_ptr<Task> task;
    int level;
    double weight;
    int row = 0;
  };
  void nonfinite_();
  // The hierarchy on the filled levels and bounds, the progress record (both levels).
  void resolve_(double t);

  std::shared_ptr<Robot> robot_;
  double dt_;
  Mat W_;
  HierarchyParams params_;
  ControllerLimits limits_;
  std::vector<Entry> entries_;
  std::vector<WeightedLevel> levels_;
  std::vector<Vec> weights_;
  std::unique_ptr<Hierarchy> hierarchy_;
  HierarchyResult result_;
  Vec lo_, up_, qdot_prev_, dv_, qt_;
  Timing timing_;
  StallMonitor monitor_;
  long solves_ = 0;
  std::vector<std::unique_ptr<CollisionGroup>> collisions_;
  std::vector<std::unique_ptr<SupportPolygon>> supports_;
  std::vector<Inequality> inequalities_;
  bool acceleration_ = false, inertia_weight_ = false;
  Vec tau_max_, h_, qddot_, tau_, a0_;
  double null_damping_ = 0.0;
  Mat M_, G_;
  Vec b_;
  double min_distance_ = std::numeric_limits<double>::infinity();
  int min_group_ = -1, min_pair_ = -1;
  void inequality_rows_(double t);
  // The closing step (add_closing): tasks, passive coordinates, buffers sized once;
  // `jacobian`: Jc_ left at the closed q (the acceleration level projects v with it).
  void close_(Eigen::Ref<Vec> q, bool jacobian);
  void passive_solve_();
  void record_closure_residual_(const Eigen::Ref<const Vec>& q, double t);
  std::vector<std::unique_ptr<Task>> closing_;
  std::vector<int> closing_frames_;  // what their residual checks read
  bool closing_all_frames_ = false;   // (or every frame)
  std::vector<int> step_frames_;      // what the step's rows read (finalize)
  bool step_all_frames_ = true;       // (or every frame)
  std::vector<int> passive_;
  Vec closure_residual_, rc_, dvc_, qc_, deltac_;
  Mat Jc_, Jp_, Gp_;
  Eigen::LLT<Mat> llt_c_;
};

}  // namespace qpik
