// The compiled twins of qpik/tasks/*.py and qpik/trajectory.py. A task maps the updated
// kinematics at q to its Jacobian J (full_dim x nv) and error e, plus the feedforward of
// its trajectory; Task::compute applies the mask, the gain and ṗ = ṗ_ff + K·e.
//
// Targets are always given: "hold the first pose" is resolved by the Python layer before
// the first compiled step, so both engines hold the same target.
#pragma once

#include <array>
#include <functional>

#include <Eigen/Dense>
#include <memory>
#include <string>
#include <vector>

#include "robot.hpp"

namespace qpik {

// Twin of trajectory.py: an offset o(t) in the task's coordinates and its rate ȯ(t).
struct Trajectory {
  // callback: a Python Trajectory subclass, called back for o(t), ȯ(t) and ö(t).
  enum class Kind { none, hold, offset, line, circle, sine, callback };
  Kind kind = Kind::none;
  std::vector<int> comps;      // offset, line, circle (two)
  std::vector<double> values;  // offset values, line delta
  // duration: a line's; a circle's smoothstep ramp of its rate (0: none, trajectory.py)
  double duration = 1.0, radius = 0.05, period = 4.0, amplitude = 0.1;
  int component = 0;  // sine
  std::function<void(double t, double* o, double* v)> call;  // callback
  std::function<void(double t, double* a)> call_acceleration;
  bool active() const { return kind != Kind::none; }
  void eval(double t, Eigen::Ref<Vec> o, Eigen::Ref<Vec> v) const;
  // ö(t) (Trajectory.acceleration): zero for hold, offset and line.
  void acceleration(double t, Eigen::Ref<Vec> a) const;

 private:
  // A circle's phase φ and its rates (Circle.phase).
  void phase(double t, double& phi, double& rate, double& rate_dot) const;
};

class Task {
 public:
  Task(int full_dim, int nv, double gain, std::vector<int> mask);
  virtual ~Task() = default;
  // Fill J_, e_ and (with a trajectory) ff_ at the robot's updated kinematics.
  virtual void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) = 0;
  // e_ from the frame placements alone (after Robot::place), for the closing step's
  // residual checks; J_ is left as it was where a task overrides it (the closures). The
  // default is the whole evaluate(), J_ too, from whatever Jacobians the robot holds: a
  // task that joins the closing step overrides it.
  virtual void evaluate_error(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) {
    evaluate(robot, q, t);
  }
  // Appends the frames whose placements evaluate_error reads and returns true, where
  // those are all it reads (the closing step then places those frames alone); false:
  // it may read any frame.
  virtual bool error_frames(std::vector<int>&) const { return false; }
  // The same for evaluate (the step's rows): the frames it reads, true where those are
  // all (the step then places those alone); false: it may read any frame.
  virtual bool frames(std::vector<int>&) const { return false; }
  // The task's rows: J (dim x nv) and ṗ = (K·e + ṗ_ff)[mask].
  void compute(const Robot& robot, const Eigen::Ref<const Vec>& q, double t,
               Eigen::Ref<Mat> J, Eigen::Ref<Vec> pdot);
  // The acceleration level's rows (Task.compute_acceleration): J and
  // ẍ = (ö + K_d (ȯ − J v) + K_p e − J̇ v)[mask], or for a task that asks a velocity
  // (K_d (K e − J v) − J̇ v)[mask]; the robot's kinematics from update_motion(q, v).
  void compute_acceleration(Robot& robot, const Eigen::Ref<const Vec>& q,
                            const Eigen::Ref<const Vec>& v, double t, Eigen::Ref<Mat> J,
                            Eigen::Ref<Vec> xdd);
  int dim() const { return static_cast<int>(mask_.size()); }
  int full_dim() const { return full_dim_; }
  // The size of a streamed velocity or acceleration (Task.reference_dim): full_dim, or a
  // grasp's object twist, 6.
  int stream_dim() const { return stream_dim_; }
  // Whether evaluate() left a feedforward in ff_ (a trajectory's; a Python task's own).
  virtual bool has_feedforward() const { return trajectory.active(); }
  // min(1, error_limit/‖e‖) over the controlled components (after evaluate).
  double error_scale() const;
  // The target from n values (Task.set_target): a frame task's 4x4 homogeneous matrix
  // (16, row-major), a centre of mass's 3, a posture's nq, a swivel angle's 1. Throws
  // std::invalid_argument for a task without a target or a wrong count.
  virtual void set_target_values(const double* values, int n);
  // The target's velocity and acceleration streamed with it (stream_dim each, in the
  // task's base coordinates: a frame task's twist rows [v; ω]); nullptr: zero. Both
  // nullptr: no streamed feedforward.
  void set_stream(const double* velocity, const double* acceleration);
  // The parameters a task takes besides its target, n values as the type reads them
  // (Task.twin_parameters: a linear task's J row-major then ṗ, a swivel's reference
  // direction). Throws std::invalid_argument for a task without any or a wrong count.
  virtual void set_parameters(const double* values, int n);
  // A scalar the task reports (swivel angle, manipulability); NaN otherwise.
  virtual double value() const;
  // J and e of the last evaluate() (full_dim rows, unmasked).
  const Mat& jacobian() const { return J_; }
  const Vec& error() const { return e_; }

  double gain;
  Trajectory trajectory;
  // Acceleration-level gains (resolved by the Python layer: Task.kp, Task.kd) and
  // whether K·e is a velocity asked for (Task.asks_velocity).
  double kp = 0.0, kd = 0.0;
  bool asks_velocity = false;
  // Whether the task's map is curved, so that the step damping acts on its rows
  // (Task.curved, set by the Python layer; singular.curved_damping).
  bool curved = true;
  // The largest ‖e‖ of the controlled components asked for at once (0: any; Task.error_limit).
  double error_limit = 0.0;

 protected:
  // J̇ v into drift_, after evaluate(); default: a constant J.
  virtual void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>& q,
                              const Eigen::Ref<const Vec>& v);
  // ö(t) in the task's coordinates into acc_ff_.
  virtual void feedforward_acceleration(const Robot& robot, double t);
  // A reference's velocity or acceleration x (full_dim, base coordinates) in the task's
  // own rows (a frame task in its frame's axes where it works in them); default: x.
  virtual void stream_rows(const Robot& robot, const Vec& x, bool acceleration,
                           Vec& out) const;

  int full_dim_, nv_;
  int stream_dim_;  // <= full_dim_: sv_ and sa_ hold it, zeros after
  std::vector<int> mask_;
  Mat J_;
  Vec e_, ff_, o_, v_, drift_, acc_ff_, acc_;
  bool streamed_ = false;
  Vec sv_, sa_, srow_;  // the streamed velocity and acceleration, a row buffer
};

// Frame tasks (twin of tasks/frame.py): rows [first, first + full_dim) of the pose.
class FrameTask : public Task {
 public:
  FrameTask(int nv, double gain, std::vector<int> mask, int fid, int first, int full_dim,
            bool log_error, bool local_axes);
  void set_target(const Mat3& R, const Vec3& p) {
    R_t = R;
    p_t = p;
  }
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;
  bool frames(std::vector<int>& out) const override {
    out.push_back(fid_);
    return true;
  }
  void set_target_values(const double* values, int n) override;

 protected:
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>& q,
                      const Eigen::Ref<const Vec>& v) override;
  void feedforward_acceleration(const Robot& robot, double t) override;
  void stream_rows(const Robot& robot, const Vec& x, bool acceleration,
                   Vec& out) const override;

 private:
  // The 6-vector x (rows [lin; ang], base axes) in the frame's axes when local, then
  // rows [first, first + full_dim) into out.
  void task_rows(const Robot& robot, Eigen::Matrix<double, 6, 1>& x, Eigen::Ref<Vec> out) const;
  int fid_, first_;
  bool log_, local_;
  Mat3 R_t = Mat3::Identity();
  Vec3 p_t = Vec3::Zero();
  Mat6X J6_, Jl_;
  Eigen::Matrix<double, 3, Eigen::Dynamic> tmp3_;
  Eigen::Matrix<double, 6, 1> e6_, off6_, vel6_;
};

// Centre of mass (twin of tasks/com.py): e = c_t − c (+ offset), J = J_c.
class ComTask : public Task {
 public:
  ComTask(int nv, double gain, std::vector<int> mask, const Vec3& target);
  void set_target(const Vec3& target) { c_t_ = target; }
  void set_target_values(const double* values, int n) override;
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;

 protected:
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>& q,
                      const Eigen::Ref<const Vec>& v) override;

 private:
  Vec3 c_t_, c_, a_;
};

// Posture (twin of tasks/posture.py): e = q_ref ⊖ q (+ offset), J = I.
class PostureTask : public Task {
 public:
  PostureTask(int nv, double gain, std::vector<int> mask, const Vec& q_ref);
  void set_target(const Vec& q_ref) { q_ref_ = q_ref; }
  void set_target_values(const double* values, int n) override;
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;
  bool frames(std::vector<int>&) const override { return true; }  // (q alone)

 private:
  Vec q_ref_, target_;  // target_: q_ref ⊕ o(t) (nq)
};

// Swivel angle of the elbow about the shoulder–wrist axis (twin of tasks/elbow.py).
class SwivelTask : public Task {
 public:
  SwivelTask(int nv, double gain, std::array<int, 3> fids, const Vec3& ref, double target);
  void set_target(double target, const Vec3& ref) {
    target_ = target;
    ref_ = ref;
  }
  void set_target_values(const double* values, int n) override;
  // The reference direction the angle is measured from (3 values).
  void set_parameters(const double* values, int n) override;
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;
  double value() const override { return angle_; }

 protected:
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>& q,
                      const Eigen::Ref<const Vec>& v) override;

 private:
  std::array<int, 3> fids_;
  Vec3 ref_;
  double target_, angle_;
  std::array<Mat6X, 3> Jp_;
  Eigen::Matrix<double, 3, Eigen::Dynamic> da_, db_, du_, dd_, dr_;
  Eigen::RowVectorXd row_, dx_, dy_;
};

// Joint-limit avoidance (twin of tasks/gradient.py): e = −∇H, J = I.
class JointLimitTask : public Task {
 public:
  JointLimitTask(int nv, double gain, const Vec& mid, const Vec& inv_span2);
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;

 private:
  Vec mid_, inv_span2_;
};

// Manipulability ascent (twin of tasks/gradient.py): e = ∇w, w = sqrt(det(J Jᵀ)).
class ManipulabilityTask : public Task {
 public:
  ManipulabilityTask(const Robot& robot, double gain, int fid, int first, int rows);
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;
  double value() const override { return w_; }

 private:
  int fid_, first_, rows_;
  std::vector<int> support_;
  Mat6X J6_;
  std::vector<Mat6X> dJ_;
  Mat Jr_, M_, X_;
  Eigen::PartialPivLU<Mat> lu_;
  double w_ = 0.0;
};

// A constant (J, ṗ) (twin of tasks/linear.py).
class LinearTask : public Task {
 public:
  LinearTask(int nv, const Mat& J, const Vec& pdot);
  void set(const Mat& J, const Vec& pdot) {
    Jc_ = J;
    pc_ = pdot;
  }
  // J (m x nv, row-major) then ṗ (m): m (nv + 1) values.
  void set_parameters(const double* values, int n) override;
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;

 private:
  Mat Jc_;
  Vec pc_;
};

// A task written in Python, a user's Task subclass (engine.py): each step calls back its
// _evaluate (and at acceleration level its drift and trajectory's acceleration), which
// leave J (full_dim x nv, row-major), e, the trajectory's feedforward and the drift in
// the Python task's own buffers; the rest — mask, gain, streams, hierarchy — is the
// compiled step's.
class CallbackTask : public Task {
 public:
  using Evaluate = std::function<void(const Eigen::Ref<const Vec>& q, double t)>;
  using Drift = std::function<void(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v,
                                   double t)>;
  // J, e, ff, drift, acc_ff: the buffers the callbacks fill (they stay the Python
  // task's, kept alive by the bindings); feedforward: whether ff and acc_ff are used.
  CallbackTask(int full_dim, int nv, double gain, std::vector<int> mask, Evaluate evaluate,
               Drift drift, const double* J, const double* e, const double* ff,
               const double* drift_values, const double* acc_ff, bool feedforward);
  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override;
  bool has_feedforward() const override { return feedforward; }
  // Whether the Python task follows a trajectory (its _evaluate then fills ff).
  bool feedforward;

 protected:
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>& q,
                      const Eigen::Ref<const Vec>& v) override;
  void feedforward_acceleration(const Robot& robot, double t) override;

 private:
  Evaluate evaluate_;
  Drift drift_call_;
  const double *J_py_, *e_py_, *ff_py_, *drift_py_, *acc_ff_py_;
  double t_ = 0.0;
};

// -- The registry of built-in task types -------------------------------------------------
// Each type's own .cpp file registers a factory under its compiled kind (the Python
// class's Task.compiled_kind) with QPIK_REGISTER_TASK; bindings.cpp has one add path for
// all of them (Controller.add_task), and one target and one parameter setter.

// What a twin is built from (Task.twin_arguments): the gain and mask, and the integers
// and reals that its type reads (frame ids, row ranges, constant vectors).
struct TaskArgs {
  double gain = 1.0;
  std::vector<int> mask;
  std::vector<int> ints;
  std::vector<double> reals;
  // Throws std::invalid_argument naming `kind` unless there are n_ints integers and
  // n_reals reals (−1: any number).
  void expect(const std::string& kind, int n_ints, int n_reals) const;
  // The frame id ints[k], checked against the robot's frames.
  int frame(const std::string& kind, const Robot& robot, std::size_t k) const;
};
using TaskFactory = std::unique_ptr<Task> (*)(const Robot& robot, const TaskArgs& args);

struct TaskRegistration {
  TaskRegistration(const char* kind, TaskFactory make);
};
// A task of a registered kind; std::invalid_argument naming the known kinds otherwise.
std::unique_ptr<Task> make_task(const std::string& kind, const Robot& robot,
                                const TaskArgs& args);
// The registered kinds, sorted.
std::vector<std::string> task_kinds();

}  // namespace qpik

// Registers `factory` (a captureless lambda or function: TaskFactory) as kind `name`.
#define QPIK_REGISTER_TASK(name, ...) \
  static const ::qpik::TaskRegistration qpik_task_##name(#name, __VA_ARGS__)
