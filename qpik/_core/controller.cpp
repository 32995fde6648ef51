// The compiled twin of qpik/controller.py; see controller.hpp.
#include "controller.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "limits.hpp"

namespace qpik {

namespace {
using Clock = std::chrono::steady_clock;
double seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}
}  // namespace

void StallMonitor::resize(std::size_t n_levels) {
  ref_.resize(n_levels);
  since_.resize(n_levels);
  stalled_.resize(n_levels);
  reset();
}

void StallMonitor::reset() {
  std::fill(ref_.begin(), ref_.end(), std::numeric_limits<double>::quiet_NaN());
  std::fill(since_.begin(), since_.end(), 0.0);
  std::fill(stalled_.begin(), stalled_.end(), false);
  last_t_ = -std::numeric_limits<double>::infinity();
}

void StallMonitor::update(double t, const std::vector<Status>& level_status,
                          const std::vector<WeightedLevel>& levels,
                          const std::vector<Vec>& weights, const Vec& x) {
  if (t < last_t_) reset();  // the controller's clock went back: a new run
  last_t_ = t;
  jx_.resize(ref_.size());
  for (std::size_t k = 0; k < ref_.size(); ++k) {
    jx_[k].noalias() = levels[k].J * x;
    double norm, delivered;
    if (k < weights.size() && weights[k].size()) {
      const auto sw = weights[k].array().sqrt();
      norm = (levels[k].p.array() * sw).matrix().norm();
      delivered = (jx_[k].array() * sw).matrix().norm();
    } else {
      norm = levels[k].p.norm();
      delivered = jx_[k].norm();
    }
    const Status s = k < level_status.size() ? level_status[k] : Status::optimal;
    const bool blocked =
        (s == Status::scaled || s == Status::least_squares || s == Status::singular) &&
        delivered < BLOCKED_SHARE * norm;
    if (!blocked || std::isnan(ref_[k]) || norm < ref_[k] * (1.0 - STALL_PROGRESS)) {
      ref_[k] = norm;
      since_[k] = t;
      stalled_[k] = false;
    } else if (t - since_[k] >= STALL_WINDOW * (1.0 - 1e-9)) {
      stalled_[k] = true;
    }
  }
}

Controller::Controller(std::shared_ptr<Robot> robot, double dt, const Mat& W,
                       const HierarchyParams& p, const ControllerLimits& limits)
    : robot_(std::move(robot)), dt_(dt), W_(W), params_(p), limits_(limits) {
  const int n = robot_->nv();
  lo_ = Vec::Constant(n, -std::numeric_limits<double>::infinity());
  up_ = Vec::Constant(n, std::numeric_limits<double>::infinity());
  qdot_prev_ = Vec::Zero(n);
  dv_ = Vec::Zero(n);
  qt_ = Vec::Zero(n);
}

void Controller::add_collision(std::unique_ptr<CollisionGroup> group) {
  collisions_.push_back(std::move(group));
  hierarchy_.reset();
}

void Controller::add_support(std::unique_ptr<SupportPolygon> support) {
  supports_.push_back(std::move(support));
  hierarchy_.reset();
}

void Controller::inequality_rows_(double t) {
  // Every group's rows at the step's kinematics, and the nearest pair of all
  // (Controller._collision_rows): the support polygons first, then the collision groups.
  inequalities_.clear();
  for (auto& s : supports_) {
    const int m = s->compute(*robot_);
    inequalities_.push_back({s->level(), &s->G(), &s->h(), m});
  }
  min_distance_ = std::numeric_limits<double>::infinity();
  min_group_ = min_pair_ = -1;
  for (std::size_t g = 0; g < collisions_.size(); ++g) {
    auto& grp = *collisions_[g];
    const int m = grp.compute(*robot_, t);
    if (m) inequalities_.push_back({grp.level(), &grp.G(), &grp.h(), m});
    if (grp.min_pair() >= 0 && grp.min_distance() < min_distance_) {
      min_distance_ = grp.min_distance();
      min_group_ = static_cast<int>(g);
      min_pair_ = grp.min_pair();
    }
  }
}

int Controller::add(std::unique_ptr<Task> task, int level, double weight) {
  entries_.push_back({std::move(task), level, weight, 0});
  hierarchy_.reset();
  return static_cast<int>(entries_.size()) - 1;
}

void Controller::finalize() {
  int n_levels = 0;
  for (const auto& e : entries_) n_levels = std::max(n_levels, e.level + 1);
  if (n_levels == 0) throw std::invalid_argument("the controller has no task: add_task() first");
  const int n = robot_->nv();
  std::vector<int> dims(static_cast<std::size_t>(n_levels), 0);
  for (auto& e : entries_) {
    e.row = dims[static_cast<std::size_t>(e.level)];
    dims[static_cast<std::size_t>(e.level)] += e.task->dim();
  }
  levels_.assign(static_cast<std::size_t>(n_levels), WeightedLevel{});
  weights_.assign(static_cast<std::size_t>(n_levels), Vec());
  for (int k = 0; k < n_levels; ++k) {
    auto& L = levels_[static_cast<std::size_t>(k)];
    L.J = Mat::Zero(dims[static_cast<std::size_t>(k)], n);
    L.p = Vec::Zero(dims[static_cast<std::size_t>(k)]);
    // Row weights only where the tasks of a level differ in weight (as controller.py).
    Vec w(dims[static_cast<std::size_t>(k)]);
    bool uniform = true;
    double first = std::numeric_limits<double>::quiet_NaN();
    for (const auto& e : entries_) {
      if (e.level != k) continue;
      w.segment(e.row, e.task->dim()).setConstant(e.weight);
      if (first != first) first = e.weight;
      uniform = uniform && e.weight == first;
    }
    if (!uniform) weights_[static_cast<std::size_t>(k)] = w;
  }
  hierarchy_ = std::make_unique<Hierarchy>(n, dims, W_, params_);
  for (int k = 0; k < n_levels; ++k) {  // the rows of curved tasks (Controller.curved_rows)
    std::vector<int> rows;
    for (const auto& e : entries_)
      if (e.level == k && e.task->curved)
        for (int i = 0; i < e.task->dim(); ++i) rows.push_back(e.row + i);
    const bool all = static_cast<int>(rows.size()) == dims[static_cast<std::size_t>(k)];
    hierarchy_->set_curved(static_cast<std::size_t>(k), all, all ? std::vector<int>() : rows);
  }
  int rows = 0;
  for (const auto& g : collisions_) rows += g->max_rows();
  for (const auto& g : supports_) rows += g->max_rows();
  if (tau_max_.size()) rows += 2 * n;
  hierarchy_->reserve_rows(rows);
  inequalities_.reserve(collisions_.size() + supports_.size() + 1);
  monitor_.resize(static_cast<std::size_t>(n_levels));
  // The frames the step's rows and its closure residual read (a Panda's pose task: 1 of
  // its 26; the Delta: 7 of 38); every frame where collisions or supports take part.
  step_frames_ = closing_frames_;
  step_all_frames_ = !collisions_.empty() || !supports_.empty() || closing_all_frames_;
  for (const auto& e : entries_) step_all_frames_ |= !e.task->frames(step_frames_);
  // (a closure is a task and a closing both: its frames once)
  std::sort(step_frames_.begin(), step_frames_.end());
  step_frames_.erase(std::unique(step_frames_.begin(), step_frames_.end()), step_frames_.end());
}

const Vec& Controller::solve(const Eigen::Ref<const Vec>& q, double t) {
  const auto t0 = Clock::now();
  if (!hierarchy_) finalize();
  robot_->update(q, step_all_frames_ ? nullptr : &step_frames_);
  const auto t1 = Clock::now();
  for (auto& e : entries_) {
    auto& L = levels_[static_cast<std::size_t>(e.level)];
    const int m = e.task->dim();
    e.task->compute(*robot_, q, t, L.J.middleRows(e.row, m), L.p.segment(e.row, m));
  }
  record_closure_residual_(q, t);
  if (limits_.enabled) {
    robot_->tangent(q, qt_);
    velocity_bounds(qt_, limits_.q_min, limits_.q_max, limits_.v_max, dt_, limits_.gain,
                    limits_.margin, qdot_prev_, limits_.accel_max, lo_, up_);
  }
  if (!collisions_.empty() || !supports_.empty()) inequality_rows_(t);
  if (inertia_weight_) {  // W = M(q) (Controller._dynamics)
    robot_->inertia(q, M_);
    hierarchy_->set_weight(M_);
  }
  const auto t2 = Clock::now();
  resolve_(t);
  qdot_prev_ = result_.qdot;
  const auto t3 = Clock::now();
  timing_ = {seconds(t0, t1), seconds(t1, t2), seconds(t2, t3), seconds(t0, t3)};
  return result_.qdot;
}

void Controller::resolve_(double t) {
  bool finite = true;
  for (const auto& L : levels_) finite = finite && L.p.allFinite();
  if (!finite)
    nonfinite_();
  else
    hierarchy_->solve(levels_, weights_, lo_, up_, result_, inequalities_);
  monitor_.update(t, result_.level_status, levels_, weights_, result_.qdot);
  ++solves_;
}

void Controller::set_acceleration(const Vec& tau_max, double null_damping) {
  const int n = robot_->nv();
  acceleration_ = true;
  tau_max_ = tau_max;
  null_damping_ = null_damping;
  M_ = Mat::Zero(n, n);
  h_ = qddot_ = tau_ = a0_ = Vec::Zero(n);
  if (tau_max_.size()) {
    G_ = Mat::Zero(2 * n, n);
    b_ = Vec::Zero(2 * n);
  }
  hierarchy_.reset();
}

void Controller::set_inertia_weight() {
  const int n = robot_->nv();
  inertia_weight_ = true;
  if (M_.rows() != n) M_ = Mat::Zero(n, n);
}

const Vec& Controller::solve_acceleration(const Eigen::Ref<const Vec>& q,
                                          const Eigen::Ref<const Vec>& v, double t) {
  // (Controller._solve_reference at level="acceleration")
  const auto t0 = Clock::now();
  if (!hierarchy_) finalize();
  const int n = robot_->nv();
  robot_->update_motion(q, v);
  const auto t1 = Clock::now();
  for (auto& e : entries_) {
    auto& L = levels_[static_cast<std::size_t>(e.level)];
    const int m = e.task->dim();
    e.task->compute_acceleration(*robot_, q, v, t, L.J.middleRows(e.row, m),
                                 L.p.segment(e.row, m));
  }
  record_closure_residual_(q, t);
  if (limits_.enabled) {
    robot_->tangent(q, qt_);
    acceleration_bounds(qt_, v, limits_.q_min, limits_.q_max, limits_.v_max, dt_,
                        limits_.gain, limits_.margin, limits_.accel_max, lo_, up_);
  }
  robot_->dynamics(q, v, M_, h_);
  if (inertia_weight_) hierarchy_->set_weight(M_);
  inequalities_.clear();
  if (tau_max_.size()) {  // |M q̈ + h| <= τ_max (acceleration.torque_rows)
    G_.topRows(n) = M_;
    G_.bottomRows(n) = -M_;
    b_.head(n) = tau_max_ - h_;
    b_.tail(n) = tau_max_ + h_;
    inequalities_.push_back({0, &G_, &b_, 2 * n});
  }
  // Solve for y = q̈ − q̈₀, q̈₀ = −K_n v: the W-smallest y brakes what the tasks leave
  // free (acceleration.py, Controller._brake_null_space).
  a0_ = -null_damping_ * v;
  for (auto& L : levels_) L.p.noalias() -= L.J * a0_;
  lo_ -= a0_;
  up_ -= a0_;
  if (tau_max_.size()) b_.noalias() -= G_ * a0_;
  const auto t2 = Clock::now();
  resolve_(t);
  qddot_ = result_.qdot + a0_;
  tau_.noalias() = M_ * qddot_;
  tau_ += h_;
  result_.qdot = v + qddot_ * dt_;
  const auto t3 = Clock::now();
  timing_ = {seconds(t0, t1), seconds(t1, t2), seconds(t2, t3), seconds(t0, t3)};
  return qddot_;
}

void Controller::step_acceleration(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v,
                                   double t, Eigen::Ref<Vec> q_next, Eigen::Ref<Vec> v_next) {
  solve_acceleration(q, v, t);
  v_next = result_.qdot;
  dv_ = v_next * dt_;
  robot_->integrate(q, dv_, q_next);
  if (closing_.empty() || passive_.empty()) return;
  close_(q_next, true);
  // v's passive coordinates moved so that J_c v = 0 at the closed q (close_ leaves J_c
  // at that q in Jc_)
  rc_.noalias() = Jc_ * v_next;
  passive_solve_();
  for (std::size_t j = 0; j < passive_.size(); ++j)
    v_next[passive_[j]] -= deltac_[static_cast<Eigen::Index>(j)];
}

void Controller::nonfinite_() {
  // A task produced NaN/inf (e.g. a singular task Jacobian): report, do not move.
  std::string bad;
  for (std::size_t k = 0; k < levels_.size(); ++k)
    if (!levels_[k].p.allFinite()) bad += (bad.empty() ? "" : ", ") + std::to_string(k);
  result_.qdot = Vec::Zero(robot_->nv());
  clip(result_.qdot, lo_, up_);
  result_.status = Status::failed;
  result_.alpha = 0.0;
  result_.residuals.assign(levels_.size(), std::numeric_limits<double>::quiet_NaN());
  result_.solver = "";
  result_.method_used = params_.nullspace ? "nullspace" : "qp";
  result_.message = "non-finite task velocity at level(s) [" + bad + "]";
  result_.level_status.assign(levels_.size(), Status::failed);
  result_.inequality_status.clear();
}

void Controller::step(const Eigen::Ref<const Vec>& q, double t, Eigen::Ref<Vec> q_next) {
  const Vec& qdot = solve(q, t);
  dv_ = qdot * dt_;
  robot_->integrate(q, dv_, q_next);
  if (!closing_.empty() && !passive_.empty()) close_(q_next, false);
}

void Controller::record_closure_residual_(const Eigen::Ref<const Vec>& q, double t) {
  // The residual at the solve's q, for Solution.closure_residual (kinematics updated).
  int row = 0;
  for (auto& c : closing_) {
    c->evaluate_error(*robot_, q, t);
    closure_residual_.segment(row, c->full_dim()) = -c->error();
    row += c->full_dim();
  }
}

void Controller::add_closing(std::unique_ptr<Task> closure) {
  if (hierarchy_) throw std::logic_error("add_closing after finalize");
  closing_.push_back(std::move(closure));
  // the frames the closing step's residual checks read (a Delta places 6 of its 38)
  closing_frames_.clear();
  closing_all_frames_ = false;
  for (const auto& c : closing_) closing_all_frames_ |= !c->error_frames(closing_frames_);
  int rows = 0;
  for (const auto& c : closing_) rows += c->full_dim();
  closure_residual_ = Vec::Zero(rows);
  rc_ = Vec::Zero(rows);
  Jc_ = Mat::Zero(rows, robot_->nv());
}

void Controller::set_passive(const std::vector<int>& passive) {
  if (hierarchy_) throw std::logic_error("set_passive after finalize");
  for (int i : passive)
    if (i < 0 || i >= robot_->nv())
      throw std::invalid_argument("passive: velocity index " + std::to_string(i) +
                                  " out of range");
  passive_ = passive;
  Jp_ = Mat::Zero(Jc_.rows(), static_cast<Eigen::Index>(passive.size()));
  const auto np = static_cast<Eigen::Index>(passive.size());
  Gp_ = Mat::Zero(np, np);
  llt_c_ = Eigen::LLT<Mat>(np);
  deltac_ = Vec::Zero(np);
  dvc_ = Vec::Zero(robot_->nv());
  qc_ = Vec::Zero(robot_->nq());
}

void Controller::passive_solve_() {
  // deltac_ = (J_pᵀJ_p + λ²I)⁻¹ J_pᵀ rc_, J_p the passive columns of Jc_
  for (std::size_t j = 0; j < passive_.size(); ++j)
    Jp_.col(static_cast<Eigen::Index>(j)) = Jc_.col(passive_[j]);
  gram_of_columns(Jp_, Gp_);
  Gp_.diagonal().array() += CLOSE_DAMPING * std::max(1.0, Gp_.diagonal().maxCoeff());
  llt_c_.compute(Gp_);
  deltac_.noalias() = Jp_.transpose() * rc_;
  llt_c_.solveInPlace(deltac_);
}

void Controller::close_(Eigen::Ref<Vec> q, bool jacobian) {
  // Gauss–Newton on the passive coordinates (qpik.closure.close_step):
  // Δ = −(J_pᵀJ_p + λ²I)⁻¹ J_pᵀ r, λ² = CLOSE_DAMPING·max(1, max diag J_pᵀJ_p): the
  // minimum-norm step, also where the closures' rows are dependent. Each iterate's
  // residual is read from its placements alone; the Jacobians where the loop steps again,
  // and with `jacobian` at the final q too (left in Jc_).
  if (passive_.empty()) return;
  // The iterates on the robot's closing Data: the step's kinematics stay at q (the IK's
  // descent and the acceleration level's outputs read them), with no update to restore.
  struct ClosingData {
    Robot& robot;
    explicit ClosingData(Robot& r) : robot(r) { robot.closing_data(true); }
    ~ClosingData() { robot.closing_data(false); }
  } closing(*robot_);
  for (int it = 0; it <= CLOSE_ITERATIONS; ++it) {
    robot_->place(q, closing_all_frames_ ? nullptr : &closing_frames_);
    int row = 0;
    for (auto& c : closing_) {
      c->evaluate_error(*robot_, q, 0.0);
      const int k = c->full_dim();
      rc_.segment(row, k) = -c->error();
      row += k;
    }
    const bool done = it == CLOSE_ITERATIONS || !(rc_.lpNorm<Eigen::Infinity>() > CLOSE_TOL);
    if (done && !jacobian) return;
    robot_->jacobians();
    row = 0;
    for (auto& c : closing_) {
      c->evaluate(*robot_, q, 0.0);
      Jc_.middleRows(row, c->full_dim()) = c->jacobian();
      row += c->full_dim();
    }
    if (done) return;
    passive_solve_();
    dvc_.setZero();
    for (std::size_t j = 0; j < passive_.size(); ++j)
      dvc_[passive_[j]] = -deltac_[static_cast<Eigen::Index>(j)];
    qc_ = q;
    robot_->integrate(qc_, dvc_, q);
  }
}

}  // namespace qpik
