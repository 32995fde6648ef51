// The compiled twins of qpik/tasks/*.py and qpik/trajectory.py; see tasks.hpp.
#include "tasks.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include <pinocchio/spatial.hpp>

namespace qpik {

namespace {
constexpr double kTwoPi = 6.283185307179586;
}

void Trajectory::eval(double t, Eigen::Ref<Vec> o, Eigen::Ref<Vec> v) const {
  o.setZero();
  v.setZero();
  switch (kind) {
    case Kind::callback: call(t, o.data(), v.data()); return;
    case Kind::none:
    case Kind::hold: return;
    case Kind::offset:
      for (std::size_t i = 0; i < comps.size(); ++i) o[comps[i]] = values[i];
      return;
    case Kind::line: {
      const double s = std::min(std::max(t / duration, 0.0), 1.0);
      const bool moving = 0.0 <= t && t < duration;
      for (std::size_t i = 0; i < comps.size(); ++i) {
        o[comps[i]] = s * values[i];
        if (moving) v[comps[i]] = values[i] / duration;
      }
      return;
    }
    case Kind::circle: {
      double phi, rate, rate_dot;
      phase(t, phi, rate, rate_dot);
      const int a = comps[0], b = comps[1];
      o[a] = radius * (std::cos(phi) - 1.0);
      o[b] = radius * std::sin(phi);
      v[a] = -radius * rate * std::sin(phi);
      v[b] = radius * rate * std::cos(phi);
      return;
    }
    case Kind::sine: {
      const double w = kTwoPi / period;
      o[component] = amplitude * std::sin(w * t);
      v[component] = amplitude * w * std::cos(w * t);
      return;
    }
  }
}

void Trajectory::phase(double t, double& phi, double& rate, double& rate_dot) const {
  const double w = kTwoPi / period, ramp = duration;
  if (ramp <= 0.0 || t >= ramp) {
    phi = w * (t - 0.5 * std::max(ramp, 0.0));
    rate = w;
    rate_dot = 0.0;
    return;
  }
  const double u = std::max(t, 0.0) / ramp;
  phi = w * ramp * (u * u * u - 0.5 * u * u * u * u);
  rate = w * (3.0 * u * u - 2.0 * u * u * u);
  rate_dot = w * (6.0 * u - 6.0 * u * u) / ramp;
}

void Trajectory::acceleration(double t, Eigen::Ref<Vec> a) const {
  a.setZero();
  if (kind == Kind::callback) {
    call_acceleration(t, a.data());
    return;
  }
  if (kind == Kind::circle) {
    double phi, rate, rate_dot;
    phase(t, phi, rate, rate_dot);
    const double c = std::cos(phi), s = std::sin(phi);
    a[comps[0]] = radius * (-rate_dot * s - rate * rate * c);
    a[comps[1]] = radius * (rate_dot * c - rate * rate * s);
  } else if (kind == Kind::sine) {
    const double w = kTwoPi / period;
    a[component] = -amplitude * w * w * std::sin(w * t);
  }
}

// -- Task --------------------------------------------------------------------------------
Task::Task(int full_dim, int nv, double gain_, std::vector<int> mask)
    : gain(gain_), full_dim_(full_dim), nv_(nv), stream_dim_(full_dim),
      mask_(std::move(mask)),
      J_(Mat::Zero(full_dim, nv)), e_(Vec::Zero(full_dim)), ff_(Vec::Zero(full_dim)),
      o_(Vec::Zero(full_dim)), v_(Vec::Zero(full_dim)), drift_(Vec::Zero(full_dim)),
      acc_ff_(Vec::Zero(full_dim)), acc_(Vec::Zero(full_dim)), sv_(Vec::Zero(full_dim)),
      sa_(Vec::Zero(full_dim)), srow_(Vec::Zero(full_dim)) {
  if (mask_.empty())
    for (int i = 0; i < full_dim; ++i) mask_.push_back(i);
}

void Task::set_target_values(const double*, int) {
  throw std::invalid_argument("this task has no target to set");
}

void Task::set_parameters(const double*, int) {
  throw std::invalid_argument("this task has no parameters to set");
}

void Task::set_stream(const double* velocity, const double* acceleration) {
  streamed_ = velocity != nullptr || acceleration != nullptr;
  for (int i = 0; i < full_dim_; ++i) {
    sv_[i] = velocity && i < stream_dim_ ? velocity[i] : 0.0;
    sa_[i] = acceleration && i < stream_dim_ ? acceleration[i] : 0.0;
  }
}

void Task::stream_rows(const Robot&, const Vec& x, bool, Vec& out) const { out = x; }

double Task::value() const { return std::numeric_limits<double>::quiet_NaN(); }

double Task::error_scale() const {
  if (!(error_limit > 0.0)) return 1.0;
  double norm2 = 0.0;
  for (int r : mask_) norm2 += e_[r] * e_[r];
  const double norm = std::sqrt(norm2);
  return norm > error_limit ? error_limit / norm : 1.0;
}

void Task::compute(const Robot& robot, const Eigen::Ref<const Vec>& q, double t,
                   Eigen::Ref<Mat> J, Eigen::Ref<Vec> pdot) {
  evaluate(robot, q, t);
  const bool own = has_feedforward();
  if (streamed_) {  // the streamed velocity joins (or is) the feedforward
    stream_rows(robot, sv_, false, srow_);
    if (own)
      ff_ += srow_;
    else
      ff_ = srow_;
  }
  const bool ff = own || streamed_;
  const double k = gain * error_scale();
  for (std::size_t i = 0; i < mask_.size(); ++i) {
    const int r = mask_[i];
    J.row(static_cast<Eigen::Index>(i)) = J_.row(r);
    pdot[static_cast<Eigen::Index>(i)] = k * e_[r] + (ff ? ff_[r] : 0.0);
  }
}

void Task::evaluate_drift(Robot&, const Eigen::Ref<const Vec>&, const Eigen::Ref<const Vec>&) {
  drift_.setZero();
}

void Task::feedforward_acceleration(const Robot&, double t) { trajectory.acceleration(t, acc_ff_); }

void Task::compute_acceleration(Robot& robot, const Eigen::Ref<const Vec>& q,
                                const Eigen::Ref<const Vec>& v, double t, Eigen::Ref<Mat> J,
                                Eigen::Ref<Vec> xdd) {
  evaluate(robot, q, t);
  evaluate_drift(robot, q, v);
  const bool own = has_feedforward();
  if (streamed_) {
    stream_rows(robot, sv_, false, srow_);
    if (own)
      ff_ += srow_;
    else
      ff_ = srow_;
  }
  acc_.noalias() = J_ * v;
  acc_ *= -kd;
  const double scale = error_scale();
  if (asks_velocity) {
    acc_ += (kd * gain * scale) * e_;
  } else {
    acc_ += (kp * scale) * e_;
    if (own || streamed_) acc_ += kd * ff_;
    if (own) {
      feedforward_acceleration(robot, t);
      acc_ += acc_ff_;
    }
    if (streamed_) {
      stream_rows(robot, sa_, true, srow_);
      acc_ += srow_;
    }
  }
  acc_ -= drift_;
  for (std::size_t i = 0; i < mask_.size(); ++i) {
    const int r = mask_[i];
    J.row(static_cast<Eigen::Index>(i)) = J_.row(r);
    xdd[static_cast<Eigen::Index>(i)] = acc_[r];
  }
}

// -- FrameTask ---------------------------------------------------------------------------
FrameTask::FrameTask(int nv, double gain_, std::vector<int> mask, int fid, int first,
                     int full_dim, bool log_error, bool local_axes)
    : Task(full_dim, nv, gain_, std::move(mask)), fid_(fid), first_(first), log_(log_error),
      local_(local_axes && !log_error), J6_(6, nv), Jl_(6, nv), tmp3_(3, nv) {}

void FrameTask::evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) {
  (void)q;
  const Mat3& R = robot.rotation(fid_);
  const Vec3& p = robot.translation(fid_);
  Mat3 Rt = R_t;
  Vec3 pt = p_t;
  if (trajectory.active()) {  // the target moved by the offset (tasks/frame.py)
    trajectory.eval(t, o_, v_);
    off6_.setZero();
    off6_.segment(first_, full_dim_) = o_;
    if (first_ + full_dim_ > 3) Rt = pinocchio::exp3(Vec3(off6_.tail<3>())) * R_t;
    pt = p_t + off6_.head<3>();
  }
  if (!log_) {  // the chapter's split error, base axes (eqs. 3-16..3-18)
    robot.frame_jacobian(fid_, Axes::base, J6_);
    e6_.head<3>() = pt - p;
    e6_.tail<3>() = pinocchio::log3(Mat3(Rt * R.transpose()));
  } else {  // r = log6(T_t⁻¹ T), J = Jlog6(T_t⁻¹ T)·J_body, e = log6(T⁻¹ T_t) = −r
    const pinocchio::SE3 T(R, p), Tt(Rt, pt);
    Eigen::Matrix<double, 6, 6> Jlog = Eigen::Matrix<double, 6, 6>::Zero();
    pinocchio::Jlog6(Tt.actInv(T), Jlog);
    robot.frame_jacobian(fid_, Axes::local, Jl_);
    J6_.noalias() = Jlog * Jl_;
    e6_ = pinocchio::log6(T.actInv(Tt)).toVector();
  }
  if (local_) {
    const Mat3 Rtr = R.transpose();
    tmp3_.noalias() = Rtr * J6_.topRows<3>();
    J6_.topRows<3>() = tmp3_;
    tmp3_.noalias() = Rtr * J6_.bottomRows<3>();
    J6_.bottomRows<3>() = tmp3_;
    e6_.head<3>() = (Rtr * e6_.head<3>()).eval();
    e6_.tail<3>() = (Rtr * e6_.tail<3>()).eval();
  }
  if (trajectory.active()) {
    vel6_.setZero();
    vel6_.segment(first_, full_dim_) = v_;
    if (log_ || local_) {  // base-frame velocity into the frame's axes
      vel6_.head<3>() = (R.transpose() * vel6_.head<3>()).eval();
      vel6_.tail<3>() = (R.transpose() * vel6_.tail<3>()).eval();
    }
    ff_ = vel6_.segment(first_, full_dim_);
  }
  J_ = J6_.middleRows(first_, full_dim_);
  e_ = e6_.segment(first_, full_dim_);
}

void FrameTask::set_target_values(const double* v, int n) {
  if (n != 16) throw std::invalid_argument("a frame task's target is a 4x4 homogeneous matrix");
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R_t(r, c) = v[4 * r + c];
    p_t[r] = v[4 * r + 3];
  }
}

void FrameTask::stream_rows(const Robot& robot, const Vec& x, bool acceleration,
                            Vec& out) const {
  // the trajectory's rule (evaluate, task_rows): a base velocity into the frame's axes
  // where the task works in them (log error: velocity only; local axes: both)
  Eigen::Matrix<double, 6, 1> full = Eigen::Matrix<double, 6, 1>::Zero();
  full.segment(first_, full_dim_) = x;
  if (local_ || (log_ && !acceleration)) {
    const Mat3 Rtr = robot.rotation(fid_).transpose();
    full.head<3>() = (Rtr * full.head<3>()).eval();
    full.tail<3>() = (Rtr * full.tail<3>()).eval();
  }
  out = full.segment(first_, full_dim_);
}

void FrameTask::task_rows(const Robot& robot, Eigen::Matrix<double, 6, 1>& x,
                          Eigen::Ref<Vec> out) const {
  if (local_) {  // the components in the frame's axes (tasks/frame.py)
    const Mat3 Rtr = robot.rotation(fid_).transpose();
    x.head<3>() = (Rtr * x.head<3>()).eval();
    x.tail<3>() = (Rtr * x.tail<3>()).eval();
  }
  out = x.segment(first_, full_dim_);
}

void FrameTask::evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>&,
                               const Eigen::Ref<const Vec>&) {
  Vec3 lin, ang;
  robot.frame_drift(fid_, lin, ang);  // J̇ v: the classical acceleration at q̈ = 0
  e6_ << lin, ang;  // e6_ is free again once evaluate() has filled e_
  task_rows(robot, e6_, drift_);
}

void FrameTask::feedforward_acceleration(const Robot& robot, double t) {
  trajectory.acceleration(t, o_);
  off6_.setZero();
  off6_.segment(first_, full_dim_) = o_;
  task_rows(robot, off6_, acc_ff_);
}

// ints: fid, first row, full_dim, log error (0/1), local axes (0/1); the target follows
// by set_target_values.
QPIK_REGISTER_TASK(frame, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("frame", 5, 0);
  const int first = a.ints[1], full = a.ints[2];
  if (first < 0 || full < 1 || first + full > 6)
    throw std::invalid_argument("frame task: rows [" + std::to_string(first) + ", " +
                                std::to_string(first + full) + ") are not rows of a pose");
  return std::make_unique<FrameTask>(robot.nv(), a.gain, a.mask, a.frame("frame", robot, 0),
                                     first, full, a.ints[3] != 0, a.ints[4] != 0);
});

// -- ComTask -----------------------------------------------------------------------------
ComTask::ComTask(int nv, double gain_, std::vector<int> mask, const Vec3& target)
    : Task(3, nv, gain_, std::move(mask)), c_t_(target), c_(Vec3::Zero()) {}

void ComTask::set_target_values(const double* v, int n) {
  if (n != 3) throw std::invalid_argument("a centre-of-mass task's target is 3 numbers");
  c_t_ = Vec3(v[0], v[1], v[2]);
}

void ComTask::evaluate(const Robot& robot, const Eigen::Ref<const Vec>&, double t) {
  robot.com_jacobian(J_, c_);
  e_ = c_t_ - c_;
  if (trajectory.active()) {
    trajectory.eval(t, o_, v_);
    e_ += o_;
    ff_ = v_;
  }
}

void ComTask::evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>& q,
                             const Eigen::Ref<const Vec>& v) {
  robot.com_drift(q, v, a_);
  drift_ = a_;
}

// No arguments; the target follows by set_target_values.
QPIK_REGISTER_TASK(com, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("com", 0, 0);
  return std::make_unique<ComTask>(robot.nv(), a.gain, a.mask, Vec3::Zero());
});

// -- PostureTask -------------------------------------------------------------------------
PostureTask::PostureTask(int nv, double gain_, std::vector<int> mask, const Vec& q_ref)
    : Task(nv, nv, gain_, std::move(mask)), q_ref_(q_ref), target_(q_ref) {
  J_.setIdentity();
}

void PostureTask::set_target_values(const double* v, int n) {
  if (n != q_ref_.size())
    throw std::invalid_argument("a posture's target is a configuration of nq numbers");
  for (int i = 0; i < n; ++i) q_ref_[i] = v[i];
}

void PostureTask::evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) {
  // q_ref ⊖ q in the tangent space; a trajectory moves the reference to q_ref ⊕ o(t)
  // (tasks/posture.py), which for 1-DoF joints is q_ref + o(t).
  const bool euclidean = robot.nq() == robot.nv();
  if (trajectory.active()) trajectory.eval(t, o_, v_);
  if (euclidean) {
    e_ = q_ref_ - q;
    if (trajectory.active()) e_ += o_;
  } else if (trajectory.active()) {
    robot.integrate(q_ref_, o_, target_);
    robot.difference(q, target_, e_);
  } else {
    robot.difference(q, q_ref_, e_);
  }
  if (trajectory.active()) ff_ = v_;
}

// No arguments; the reference configuration follows by set_target_values.
QPIK_REGISTER_TASK(posture, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("posture", 0, 0);
  return std::make_unique<PostureTask>(robot.nv(), a.gain, a.mask, Vec::Zero(robot.nq()));
});

// -- SwivelTask --------------------------------------------------------------------------
namespace {
// The shoulder–wrist axis u (|w − s| = L), the elbow's offset b = e − s, its part d
// normal to the axis and the reference's r: what ψ = atan2(u·(r × d), r·d) is made of.
struct SwivelGeometry {
  SwivelGeometry(const Vec3& s, const Vec3& el, const Vec3& w, const Vec3& ref)
      : L((w - s).norm()), u((w - s) / L), b(el - s), ub(u.dot(b)), d(b - ub * u),
        refu(ref.dot(u)), r(ref - refu * u) {}
  double L;
  Vec3 u, b;
  double ub;
  Vec3 d;
  double refu;
  Vec3 r;
};
}  // namespace

SwivelTask::SwivelTask(int nv, double gain_, std::array<int, 3> fids, const Vec3& ref,
                       double target)
    : Task(1, nv, gain_, {}), fids_(fids), ref_(ref), target_(target),
      angle_(std::numeric_limits<double>::quiet_NaN()),
      Jp_{Mat6X(6, nv), Mat6X(6, nv), Mat6X(6, nv)}, da_(3, nv), db_(3, nv), du_(3, nv),
      dd_(3, nv), dr_(3, nv), row_(nv), dx_(nv), dy_(nv) {}

void SwivelTask::set_target_values(const double* v, int n) {
  if (n != 1) throw std::invalid_argument("a swivel task's target is one angle");
  target_ = v[0];
}

void SwivelTask::set_parameters(const double* v, int n) {
  if (n != 3) throw std::invalid_argument("a swivel task's reference direction is 3 numbers");
  ref_ = Vec3(v[0], v[1], v[2]);
}

// ints: the shoulder's, elbow's and wrist's frame ids; the angle and the reference
// direction follow by set_target_values and set_parameters.
QPIK_REGISTER_TASK(swivel, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("swivel", 3, 0);
  const std::array<int, 3> fids{a.frame("swivel", robot, 0), a.frame("swivel", robot, 1),
                                a.frame("swivel", robot, 2)};
  return std::make_unique<SwivelTask>(robot.nv(), a.gain, fids, Vec3::UnitZ(), 0.0);
});

void SwivelTask::evaluate(const Robot& robot, const Eigen::Ref<const Vec>&, double t) {
  for (int i = 0; i < 3; ++i) robot.frame_jacobian(fids_[i], Axes::base, Jp_[i]);
  const Vec3& s = robot.translation(fids_[0]);
  const Vec3& el = robot.translation(fids_[1]);
  const Vec3& w = robot.translation(fids_[2]);
  // ψ = atan2(u·(r × d), r·d) and its gradient by the chain rule (tasks/elbow.py).
  const SwivelGeometry g(s, el, w, ref_);
  const Vec3 &u = g.u, &b = g.b, &d = g.d, &r = g.r;
  const double L = g.L, ub = g.ub, refu = g.refu;
  da_ = Jp_[2].topRows<3>() - Jp_[0].topRows<3>();
  db_ = Jp_[1].topRows<3>() - Jp_[0].topRows<3>();
  row_.noalias() = u.transpose() * da_;  // du = (I − uuᵀ) da / L
  du_ = da_;
  du_.noalias() -= u * row_;
  du_ /= L;
  row_.noalias() = u.transpose() * db_;  // dd = db − u (u·db + b·du) − (u·b) du
  row_.noalias() += b.transpose() * du_;
  dd_ = db_;
  dd_.noalias() -= u * row_;
  dd_ -= ub * du_;
  row_.noalias() = ref_.transpose() * du_;  // dr = −(ref·u) du − u (ref·du)
  dr_ = -refu * du_;
  dr_.noalias() -= u * row_;
  const Vec3 rxd = r.cross(d);
  const double x = r.dot(d), y = u.dot(rxd);
  const double rho2 = x * x + y * y;
  angle_ = std::atan2(y, x);
  if (rho2 < 1e-18 || L < 1e-9) {
    // Elbow on the shoulder–wrist axis: ψ and its gradient are undefined; no motion.
    J_.setZero();
  } else {
    dx_.noalias() = d.transpose() * dr_;
    dx_.noalias() += r.transpose() * dd_;
    dy_.noalias() = rxd.transpose() * du_;
    dy_.noalias() += d.cross(u).transpose() * dr_;
    dy_.noalias() += u.cross(r).transpose() * dd_;
    J_.row(0) = (x * dy_ - y * dx_) / rho2;
  }
  double goal = target_;
  if (trajectory.active()) {
    trajectory.eval(t, o_, v_);
    goal += o_[0];
    ff_[0] = v_[0];
  }
  const double diff = goal - angle_;
  e_[0] = std::atan2(std::sin(diff), std::cos(diff));  // wrapped to (−π, π]
}

namespace {
// ∇ψ · [ṡ; ė; ẇ]: the chain rule of SwivelTask::evaluate for one column of point rates
// (tasks/elbow.py's _swivel_jacobian with 3 x 1 Jacobians).
double swivel_rate(const Vec3& s, const Vec3& el, const Vec3& w, const Vec3& ref,
                   const Vec3& vs, const Vec3& ve, const Vec3& vw) {
  const SwivelGeometry g(s, el, w, ref);
  const Vec3 &u = g.u, &b = g.b, &d = g.d, &r = g.r;
  const double L = g.L, ub = g.ub, refu = g.refu;
  const Vec3 da = vw - vs, db = ve - vs;
  const Vec3 du = (da - u * u.dot(da)) / L;
  const Vec3 dd = db - u * (u.dot(db) + b.dot(du)) - ub * du;
  const Vec3 dr = -refu * du - u * ref.dot(du);
  const Vec3 rxd = r.cross(d);
  const double x = r.dot(d), y = u.dot(rxd);
  const double rho2 = x * x + y * y;
  if (rho2 < 1e-18 || L < 1e-9) return 0.0;
  const double dx = d.dot(dr) + r.dot(dd);
  const double dy = rxd.dot(du) + d.cross(u).dot(dr) + u.cross(r).dot(dd);
  return (x * dy - y * dx) / rho2;
}
}  // namespace

void SwivelTask::evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>&,
                                const Eigen::Ref<const Vec>& v) {
  // ψ̈ at q̈ = 0: ∇ψ · p̈ + ṗᵀ ∇²ψ ṗ, the curvature term a central difference of the
  // rate along p + hṗ, h moving the points by 1e-7 m (tasks/elbow.py).
  std::array<Vec3, 3> p, vel, acc;
  Vec3 ang;
  double scale = 0.0;
  for (std::size_t i = 0; i < 3; ++i) {
    p[i] = robot.translation(fids_[i]);
    vel[i].noalias() = Jp_[i].topRows<3>() * v;
    robot.frame_drift(fids_[i], acc[i], ang);
    scale = std::max(scale, vel[i].norm());
  }
  double drift = swivel_rate(p[0], p[1], p[2], ref_, acc[0], acc[1], acc[2]);
  if (scale > 1e-12) {
    const double h = 1e-7 / scale;
    const double ahead = swivel_rate(p[0] + h * vel[0], p[1] + h * vel[1], p[2] + h * vel[2],
                                     ref_, vel[0], vel[1], vel[2]);
    const double behind = swivel_rate(p[0] - h * vel[0], p[1] - h * vel[1],
                                      p[2] - h * vel[2], ref_, vel[0], vel[1], vel[2]);
    drift += (ahead - behind) / (2.0 * h);
  }
  drift_[0] = drift;
}

// -- JointLimitTask ----------------------------------------------------------------------
JointLimitTask::JointLimitTask(int nv, double gain_, const Vec& mid, const Vec& inv_span2)
    : Task(nv, nv, gain_, {}), mid_(mid), inv_span2_(inv_span2) {
  J_.setIdentity();
}

void JointLimitTask::evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double) {
  robot.tangent(q, e_);  // the joints' positions, per velocity coordinate
  e_ = -((e_ - mid_).cwiseProduct(inv_span2_));
}

// reals: the middle of each range (nv), then 1/span² (nv; 0 where unlimited).
QPIK_REGISTER_TASK(joint_limit, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  const int nv = robot.nv();
  a.expect("joint_limit", 0, 2 * nv);
  const Eigen::Map<const Vec> reals(a.reals.data(), 2 * nv);
  return std::make_unique<JointLimitTask>(nv, a.gain, reals.head(nv), reals.tail(nv));
});

// -- ManipulabilityTask ------------------------------------------------------------------
ManipulabilityTask::ManipulabilityTask(const Robot& robot, double gain_, int fid, int first,
                                       int rows)
    : Task(robot.nv(), robot.nv(), gain_, {}), fid_(fid), first_(first), rows_(rows),
      support_(robot.support(fid)), J6_(6, robot.nv()),
      dJ_(static_cast<std::size_t>(robot.nv()), Mat6X::Zero(6, robot.nv())),
      Jr_(rows, robot.nv()), M_(rows, rows), X_(rows, robot.nv()), lu_(rows) {
  J_.setIdentity();
}

void ManipulabilityTask::evaluate(const Robot& robot, const Eigen::Ref<const Vec>&, double) {
  robot.frame_jacobian(fid_, Axes::base, J6_);
  const auto& rev = robot.revolute();
  for (auto& M : dJ_) M.setZero();
  // ∂J/∂q_k from the joint axes b (eqs. 3-26/3-27): a revolute joint k upstream of i
  // rotates column i; a joint at or downstream of i moves the frame origin by J_lin,k.
  for (std::size_t pi = 0; pi < support_.size(); ++pi) {
    const int i = support_[pi];
    const Vec3 b_i = J6_.block<3, 1>(3, i);
    for (std::size_t pk = 0; pk < support_.size(); ++pk) {
      const int k = support_[pk];
      auto& D = dJ_[static_cast<std::size_t>(k)];
      if (pk < pi) {
        if (rev[static_cast<std::size_t>(k)]) {
          const Vec3 b_k = J6_.block<3, 1>(3, k);
          D.block<3, 1>(0, i) = b_k.cross(Vec3(J6_.block<3, 1>(0, i)));
          D.block<3, 1>(3, i) = b_k.cross(Vec3(J6_.block<3, 1>(3, i)));
        }
      } else if (rev[static_cast<std::size_t>(i)]) {
        D.block<3, 1>(0, i) = b_i.cross(Vec3(J6_.block<3, 1>(0, k)));
      }
    }
  }
  Jr_ = J6_.middleRows(first_, rows_);
  M_.noalias() = Jr_ * Jr_.transpose();
  lu_.compute(M_);
  w_ = std::sqrt(std::max(lu_.determinant(), 0.0));
  if (w_ == 0.0) {
    e_.setZero();
    return;
  }
  X_ = lu_.solve(Jr_);  // (J Jᵀ)⁻¹ J
  for (int k = 0; k < nv_; ++k)
    e_[k] = w_ * X_.cwiseProduct(dJ_[static_cast<std::size_t>(k)].middleRows(first_, rows_))
                     .sum();
}

// ints: fid, first row, number of rows of the frame's Jacobian.
QPIK_REGISTER_TASK(manipulability,
                   [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("manipulability", 3, 0);
  const int first = a.ints[1], rows = a.ints[2];
  if (first < 0 || rows < 1 || first + rows > 6 || rows > robot.nv())
    throw std::invalid_argument("manipulability task: rows [" + std::to_string(first) + ", " +
                                std::to_string(first + rows) + ") of a pose, at most nv");
  return std::make_unique<ManipulabilityTask>(robot, a.gain, a.frame("manipulability", robot, 0),
                                              first, rows);
});

// -- LinearTask --------------------------------------------------------------------------
LinearTask::LinearTask(int nv, const Mat& J, const Vec& pdot)
    : Task(static_cast<int>(J.rows()), nv, 1.0, {}), Jc_(J), pc_(pdot) {}

void LinearTask::evaluate(const Robot&, const Eigen::Ref<const Vec>&, double) {
  J_ = Jc_;
  e_ = pc_;
}

void LinearTask::set_parameters(const double* v, int n) {
  const int m = full_dim_;
  if (n != m * (nv_ + 1))
    throw std::invalid_argument("a linear task's parameters are J (" + std::to_string(m) +
                                " x " + std::to_string(nv_) + ", row-major) and its ṗ");
  Jc_ = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      v, m, nv_);
  pc_ = Eigen::Map<const Vec>(v + m * nv_, m);
}

// ints: m, the number of rows; J and ṗ follow by set_parameters.
QPIK_REGISTER_TASK(linear, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("linear", 1, 0);
  if (a.ints[0] < 1) throw std::invalid_argument("linear task: at least one row");
  return std::make_unique<LinearTask>(robot.nv(), Mat::Zero(a.ints[0], robot.nv()),
                                      Vec::Zero(a.ints[0]));
});

// -- CallbackTask ------------------------------------------------------------------------
CallbackTask::CallbackTask(int full_dim, int nv, double gain_, std::vector<int> mask,
                           Evaluate evaluate, Drift drift, const double* J, const double* e,
                           const double* ff, const double* drift_values, const double* acc_ff,
                           bool feedforward)
    : Task(full_dim, nv, gain_, std::move(mask)), feedforward(feedforward),
      evaluate_(std::move(evaluate)), drift_call_(std::move(drift)), J_py_(J), e_py_(e),
      ff_py_(ff), drift_py_(drift_values), acc_ff_py_(acc_ff) {}

void CallbackTask::evaluate(const Robot&, const Eigen::Ref<const Vec>& q, double t) {
  t_ = t;
  evaluate_(q, t);
  J_ = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      J_py_, full_dim_, nv_);
  e_ = Eigen::Map<const Vec>(e_py_, full_dim_);
  if (feedforward) ff_ = Eigen::Map<const Vec>(ff_py_, full_dim_);
}

void CallbackTask::evaluate_drift(Robot&, const Eigen::Ref<const Vec>& q,
                                  const Eigen::Ref<const Vec>& v) {
  drift_call_(q, v, t_);
  drift_ = Eigen::Map<const Vec>(drift_py_, full_dim_);
}

void CallbackTask::feedforward_acceleration(const Robot&, double) {
  acc_ff_ = Eigen::Map<const Vec>(acc_ff_py_, full_dim_);
}

// -- The registry --------------------------------------------------------------------------
namespace {
// Built on first use, so that registrations in any translation unit find it.
std::map<std::string, TaskFactory>& registry() {
  static std::map<std::string, TaskFactory> factories;
  return factories;
}
}  // namespace

TaskRegistration::TaskRegistration(const char* kind, TaskFactory make) {
  if (!registry().emplace(kind, make).second)
    throw std::logic_error(std::string("task kind registered twice: ") + kind);
}

void TaskArgs::expect(const std::string& kind, int n_ints, int n_reals) const {
  const bool ints_ok = n_ints < 0 || static_cast<int>(ints.size()) == n_ints;
  const bool reals_ok = n_reals < 0 || static_cast<int>(reals.size()) == n_reals;
  if (!ints_ok || !reals_ok)
    throw std::invalid_argument(kind + " task: expected " + std::to_string(n_ints) +
                                " integers and " + std::to_string(n_reals) + " reals, got " +
                                std::to_string(ints.size()) + " and " +
                                std::to_string(reals.size()));
}

int TaskArgs::frame(const std::string& kind, const Robot& robot, std::size_t k) const {
  const int fid = ints.at(k);
  if (fid < 0 || fid >= static_cast<int>(robot.frame_names().size()))
    throw std::invalid_argument(kind + " task: frame id " + std::to_string(fid) +
                                " is not a frame of the robot");
  return fid;
}

std::unique_ptr<Task> make_task(const std::string& kind, const Robot& robot,
                                const TaskArgs& args) {
  const auto it = registry().find(kind);
  if (it == registry().end()) {
    std::string known;
    for (const auto& k : task_kinds()) known += (known.empty() ? "" : ", ") + k;
    throw std::invalid_argument("unknown task kind '" + kind + "' (compiled kinds: " + known +
                                ")");
  }
  auto task = it->second(robot, args);
  for (int c : args.mask)
    if (c < 0 || c >= task->full_dim())
      throw std::invalid_argument(kind + " task: mask entry " + std::to_string(c) +
                                  " is not in 0.." + std::to_string(task->full_dim() - 1));
  return task;
}

std::vector<std::string> task_kinds() {
  std::vector<std::string> kinds;
  for (const auto& [k, f] : registry()) kinds.push_back(k);
  return kinds;
}

}  // namespace qpik
