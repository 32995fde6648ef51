// The compiled twin of qpik/robot.py: a Pinocchio model built from the same URDF with the
// same locked joints, its kinematics at q, frame placements and frame Jacobians.
//
// Only this header's users pay for Pinocchio's spatial types; the model and its data
// stay behind the Impl pointer so that the hierarchy never includes Pinocchio.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace qpik {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using Mat6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

// Axes of a frame Jacobian: the chapter's base-aligned axes at the frame origin (eqs.
// 3-16..3-18, Pinocchio's LOCAL_WORLD_ALIGNED) or the frame's own axes (LOCAL).
enum class Axes { base, local };

class Robot {
 public:
  // Build from URDF text with the root joint of `base` ("fixed", "planar", "floating")
  // and lock `locked_names` at `locked_values` (as qpik.robot._lock: a continuous joint's
  // angle becomes its (cos, sin)).
  Robot(const std::string& urdf_xml, const std::string& base,
        const std::vector<std::string>& locked_names, const std::vector<double>& locked_values);
  // A copy of a Python pinocchio.Model (the PyObject*) of the Pinocchio this module was
  // built against: a model that no URDF describes (an MJCF file's, with the frames its
  // closures added). `base` as above, for the caller's bookkeeping.
  Robot(void* py_model, const std::string& base);
  ~Robot();
  Robot(const Robot&) = delete;
  Robot& operator=(const Robot&) = delete;

  // "fixed", "planar" or "floating".
  const std::string& base() const { return base_; }
  int nq() const;
  int nv() const;
  std::vector<std::string> joint_names() const;
  std::vector<std::string> frame_names() const;
  // Index of a frame, or -1.
  int find_frame(const std::string& name) const;
  Vec lower_position_limit() const;
  Vec upper_position_limit() const;
  Vec velocity_limit() const;
  // Joints that move frame `fid` (its parent joint and ancestors), as velocity indices,
  // and whether each joint of the model is revolute (else prismatic).
  std::vector<int> support(int fid) const;
  const std::vector<bool>& revolute() const { return revolute_; }
  // Per velocity coordinate, the index of its joint's position in q for a 1-DoF joint
  // (nq = nv = 1), else 0: the position limits' q is q[tangent_index] (qpik/limits.py).
  const Eigen::VectorXi& tangent_index() const { return tangent_index_; }
  // out = q[tangent_index] (no allocation).
  void tangent(const Eigen::Ref<const Vec>& q, Eigen::Ref<Vec> out) const;
  // Whether the unit quaternions and (cos, sin) pairs of q have norm 1 within 1e-6.
  bool normalized(const Eigen::Ref<const Vec>& q) const;

  // Joint Jacobians and frame placements at q (the step's one kinematics pass);
  // `frames` (null: every frame) the frames placed, all of them where a Python Data is
  // shared. After a partial update fresh_frames() places the others.
  void update(const Eigen::Ref<const Vec>& q, const std::vector<int>* frames = nullptr);
  // Every frame placed at the last update's q (the bindings' readers call it first).
  void fresh_frames();
  // The placements alone (forward kinematics, frames) at q, then on demand the joint
  // Jacobians of those placements: update(q) in two halves, for a Newton loop that reads
  // residuals at every iterate and Jacobians only where it steps again (Controller's
  // closing). Neither is given to a shared Python Data.
  // `frames` (null: every frame) are the frames whose placements are updated.
  void place(const Eigen::Ref<const Vec>& q, const std::vector<int>* frames = nullptr);
  void jacobians();
  // With `on`, place(), jacobians(), rotation(), translation() and frame_jacobian() work
  // on a Data of their own, so that the closing step's iterates leave the step's
  // kinematics (update's) as they are; off again: the step's.
  void closing_data(bool on);
  // Give every update's kinematics (joint placements oMi and liMi, joint Jacobians J,
  // frame placements oMf, and after update_motion the joints' v and a) to a Python
  // pinocchio.Data of the same model too (`py_data`: its PyObject*), so that a task
  // written in Python reads the step's kinematics without computing them again. Throws
  // std::invalid_argument when it is not a pinocchio.Data of this model.
  void share_data(void* py_data);
  bool shares_data() const;
  // update(q), and the joint velocities v with zero acceleration (the acceleration
  // level's kinematics: frame velocities and drifts J̇ v).
  void update_motion(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v);
  // After update_motion(): a frame's classical acceleration at q̈ = 0 in base axes,
  // J̇ v = [a; α] (Pinocchio's getFrameClassicalAcceleration).
  void frame_drift(int fid, Vec3& linear, Vec3& angular) const;
  // The centre of mass's acceleration at q̈ = 0, J̇_c v (recomputes the kinematics at
  // (q, v, 0), as tasks/com.py).
  void com_drift(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v, Vec3& a);
  // The joint-space inertia M(q) (symmetric; CRBA, on data of its own, M sized nv x nv).
  void inertia(const Eigen::Ref<const Vec>& q, Mat& M);
  // inertia(q, M) and h(q, v) = RNEA(q, v, 0), on the same data (h sized nv).
  void dynamics(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v, Mat& M,
                Vec& h);
  // After update(): placement of a frame in the base frame.
  const Mat3& rotation(int fid) const;
  const Vec3& translation(int fid) const;
  // After update(): the centre of mass c and its 3 x nv Jacobian (Pinocchio's
  // jacobianCenterOfMass at the update's kinematics; twin of tasks/com.py).
  void com_jacobian(Eigen::Ref<Mat> J, Vec3& c) const;
  // After update(): the 6 x nv Jacobian of a frame, rows [v; ω].
  void frame_jacobian(int fid, Axes axes, Eigen::Ref<Mat6X> J) const;
  // q ⊕ dq on the configuration manifold (dq = qdot·dt, computed by the caller).
  void integrate(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& dq,
                 Eigen::Ref<Vec> out) const;
  // q1 ⊖ q0: the velocity (nv) that moves q0 to q1 in unit time (pinocchio::difference).
  void difference(const Eigen::Ref<const Vec>& q0, const Eigen::Ref<const Vec>& q1,
                  Eigen::Ref<Vec> out) const;

 private:
  bool partial_frames_ = false;  // the step's data has only some frames placed
  friend class CollisionGroup;  // reads the model and data (collision.cpp)
  void init_();  // data, joint kinds and tangent index of impl_->model
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string base_;
  std::vector<bool> revolute_;
  Eigen::VectorXi tangent_index_;
};

// The rotation and translation of a Python pinocchio.SE3 in place (the object's own
// storage, valid while it lives), through Boost.Python as Robot::share_data; false when
// the object is not one. A streamed frame target reaches the twin without a copy on
// the Python side (Task.set_target's fast path).
bool se3_parts(void* py_object, Mat3** rotation, Vec3** translation);

}  // namespace qpik
