// The compiled twin of qpik/robot.py; see robot.hpp.
#include "robot.hpp"

#include <cmath>
#include <stdexcept>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/parsers/urdf.hpp>

// Python's pinocchio.Data is a Boost.Python object: its C++ Data comes out by extract,
// through the converter registry of the libboost_python that pinocchio's module loaded.
#include <boost/python/extract.hpp>
#include <boost/python/handle.hpp>
#include <boost/python/object.hpp>

#include "robot_impl.hpp"

namespace qpik {

pinocchio::Model full_model(const std::string& urdf, bool is_path, const std::string& base) {
  pinocchio::Model full;
  if (base == "fixed") {
    if (is_path) pinocchio::urdf::buildModel(urdf, full);
    else pinocchio::urdf::buildModelFromXML(urdf, full);
  } else if (base == "planar") {
    if (is_path) pinocchio::urdf::buildModel(urdf, pinocchio::JointModelPlanar(), full);
    else pinocchio::urdf::buildModelFromXML(urdf, pinocchio::JointModelPlanar(), full);
  } else if (base == "floating") {
    if (is_path) pinocchio::urdf::buildModel(urdf, pinocchio::JointModelFreeFlyer(), full);
    else pinocchio::urdf::buildModelFromXML(urdf, pinocchio::JointModelFreeFlyer(), full);
  } else {
    throw std::invalid_argument("base must be 'fixed', 'planar' or 'floating', got '" + base +
                                "'");
  }
  return full;
}

Vec locked_configuration(const pinocchio::Model& full, const std::vector<std::string>& names,
                         const std::vector<double>& values,
                         std::vector<pinocchio::JointIndex>& ids) {
  // As qpik.robot.locked_configuration: the neutral configuration with the locked joints
  // at their values (a continuous joint's angle as its cos, sin).
  Vec q_ref = pinocchio::neutral(full);
  ids.clear();
  for (std::size_t k = 0; k < names.size(); ++k) {
    if (!full.existJointName(names[k]))
      throw std::invalid_argument("locked joint '" + names[k] + "' is not in the model");
    const auto jid = full.getJointId(names[k]);
    const auto& joint = full.joints[jid];
    if (joint.nq() == 1) {
      q_ref[joint.idx_q()] = values[k];
    } else if (joint.nq() == 2 && joint.nv() == 1) {
      q_ref[joint.idx_q()] = std::cos(values[k]);
      q_ref[joint.idx_q() + 1] = std::sin(values[k]);
    } else {
      throw std::invalid_argument("locked joint '" + names[k] + "' is not a 1-DoF joint");
    }
    ids.push_back(jid);
  }
  return q_ref;
}

namespace {

pinocchio::Model build(const std::string& urdf_xml, const std::string& base,
                       const std::vector<std::string>& names,
                       const std::vector<double>& values) {
  pinocchio::Model full = full_model(urdf_xml, false, base);
  if (names.empty()) return full;
  std::vector<pinocchio::JointIndex> ids;
  const Vec q_ref = locked_configuration(full, names, values, ids);
  pinocchio::Model reduced;
  pinocchio::buildReducedModel(full, ids, q_ref, reduced);
  return reduced;
}

// A Python object (a PyObject*) borrowed for Boost.Python's extract of Pinocchio's own
// C++ objects behind it.
boost::python::object py_object(void* p) {
  namespace bp = boost::python;
  return bp::object{bp::handle<>(bp::borrowed(static_cast<PyObject*>(p)))};
}

}  // namespace

Robot::Robot(const std::string& urdf_xml, const std::string& base,
             const std::vector<std::string>& locked_names,
             const std::vector<double>& locked_values)
    : impl_(std::make_unique<Impl>()), base_(base) {
  if (locked_names.size() != locked_values.size())
    throw std::invalid_argument("locked joint names and values differ in length");
  impl_->model = build(urdf_xml, base, locked_names, locked_values);
  init_();
}

Robot::Robot(void* py_model, const std::string& base)
    : impl_(std::make_unique<Impl>()), base_(base) {
  boost::python::extract<const pinocchio::Model&> model(py_object(py_model));
  if (!model.check())
    throw std::invalid_argument("Robot: not a pinocchio.Model (or not of the Pinocchio "
                                "this module was built against)");
  impl_->model = model();
  init_();
}

void Robot::init_() {
  const auto& m = impl_->model;
  impl_->data = pinocchio::Data(m);
  impl_->dyn = pinocchio::Data(m);
  impl_->closing = pinocchio::Data(m);
  impl_->kin = &impl_->data;
  impl_->zero = Eigen::VectorXd::Zero(m.nv);
  revolute_.assign(static_cast<std::size_t>(m.nv), false);
  tangent_index_ = Eigen::VectorXi::Zero(m.nv);
  for (pinocchio::JointIndex j = 1; j < m.joints.size(); ++j) {
    const auto& joint = m.joints[j];
    const std::string kind = joint.shortname();
    // 1-DoF joints: JointModelR{X,Y,Z}, JointModelRevoluteUnaligned, the continuous
    // JointModelRUB{X,Y,Z} (revolute); prismatic otherwise. The base is neither.
    if (joint.nv() == 1)
      revolute_[static_cast<std::size_t>(joint.idx_v())] = kind.rfind("JointModelR", 0) == 0;
    if (joint.nq() == 1 && joint.nv() == 1) tangent_index_[joint.idx_v()] = joint.idx_q();
  }
}

void Robot::tangent(const Eigen::Ref<const Vec>& q, Eigen::Ref<Vec> out) const {
  for (Eigen::Index i = 0; i < out.size(); ++i) out[i] = q[tangent_index_[i]];
}

bool Robot::normalized(const Eigen::Ref<const Vec>& q) const {
  return impl_->model.nq == impl_->model.nv || pinocchio::isNormalized(impl_->model, q, 1e-6);
}

void Robot::difference(const Eigen::Ref<const Vec>& q0, const Eigen::Ref<const Vec>& q1,
                       Eigen::Ref<Vec> out) const {
  pinocchio::difference(impl_->model, q0, q1, out);
}

Robot::~Robot() = default;

int Robot::nq() const { return impl_->model.nq; }
int Robot::nv() const { return impl_->model.nv; }

std::vector<std::string> Robot::joint_names() const {
  const auto& names = impl_->model.names;
  return {names.begin() + 1, names.end()};
}

std::vector<std::string> Robot::frame_names() const {
  std::vector<std::string> out;
  for (const auto& f : impl_->model.frames) out.push_back(f.name);
  return out;
}

int Robot::find_frame(const std::string& name) const {
  const auto& m = impl_->model;
  return m.existFrame(name) ? static_cast<int>(m.getFrameId(name)) : -1;
}

Vec Robot::lower_position_limit() const { return impl_->model.lowerPositionLimit; }
Vec Robot::upper_position_limit() const { return impl_->model.upperPositionLimit; }
Vec Robot::velocity_limit() const { return impl_->model.velocityLimit; }

std::vector<int> Robot::support(int fid) const {
  const auto& m = impl_->model;
  const auto joint = m.frames[static_cast<std::size_t>(fid)].parentJoint;
  std::vector<int> out;
  for (std::size_t k = 1; k < m.supports[joint].size(); ++k)
    out.push_back(m.joints[m.supports[joint][k]].idx_v());
  return out;
}

namespace {
// The kinematics of an update into the Python robot's Data (same sizes: no allocation).
void copy_kinematics(const pinocchio::Data& from, pinocchio::Data& to, bool motion) {
  to.oMi = from.oMi;
  to.liMi = from.liMi;
  to.J = from.J;
  to.oMf = from.oMf;
  if (motion) {
    to.v = from.v;
    to.a = from.a;
  }
}
}  // namespace

void Robot::update(const Eigen::Ref<const Vec>& q, const std::vector<int>* frames) {
  pinocchio::computeJointJacobians(impl_->model, impl_->data, q);
  partial_frames_ = frames != nullptr && !impl_->shared;
  if (partial_frames_) {
    for (int fid : *frames)
      pinocchio::updateFramePlacement(impl_->model, impl_->data,
                                      static_cast<pinocchio::FrameIndex>(fid));
  } else {
    pinocchio::updateFramePlacements(impl_->model, impl_->data);
  }
  if (impl_->shared) copy_kinematics(impl_->data, *impl_->shared, false);
}

void Robot::fresh_frames() {
  if (!partial_frames_) return;
  pinocchio::updateFramePlacements(impl_->model, impl_->data);
  partial_frames_ = false;
}

void Robot::place(const Eigen::Ref<const Vec>& q, const std::vector<int>* frames) {
  pinocchio::forwardKinematics(impl_->model, *impl_->kin, q);
  if (impl_->kin == &impl_->data) partial_frames_ = frames != nullptr;
  if (frames == nullptr) {
    pinocchio::updateFramePlacements(impl_->model, *impl_->kin);
    return;
  }
  for (int fid : *frames)
    pinocchio::updateFramePlacement(impl_->model, *impl_->kin,
                                    static_cast<pinocchio::FrameIndex>(fid));
}

void Robot::jacobians() { pinocchio::computeJointJacobians(impl_->model, *impl_->kin); }

void Robot::closing_data(bool on) { impl_->kin = on ? &impl_->closing : &impl_->data; }

void Robot::update_motion(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v) {
  pinocchio::computeJointJacobians(impl_->model, impl_->data, q);
  pinocchio::forwardKinematics(impl_->model, impl_->data, q, v, impl_->zero);
  pinocchio::updateFramePlacements(impl_->model, impl_->data);
  partial_frames_ = false;
  if (impl_->shared) copy_kinematics(impl_->data, *impl_->shared, true);
}

void Robot::share_data(void* py_data) {
  boost::python::extract<pinocchio::Data&> data(py_object(py_data));
  if (!data.check())
    throw std::invalid_argument("share_data: not a pinocchio.Data (or not of the Pinocchio "
                                "this module was built against)");
  pinocchio::Data& d = data();
  const pinocchio::Data& own = impl_->data;
  if (d.oMi.size() != own.oMi.size() || d.oMf.size() != own.oMf.size() ||
      d.J.cols() != own.J.cols() || d.v.size() != own.v.size())
    throw std::invalid_argument("share_data: the pinocchio.Data is not of this robot's model");
  impl_->shared = &d;
}

bool Robot::shares_data() const { return impl_->shared != nullptr; }

void Robot::frame_drift(int fid, Vec3& linear, Vec3& angular) const {
  const pinocchio::Motion a = pinocchio::getFrameClassicalAcceleration(
      impl_->model, impl_->data, static_cast<pinocchio::FrameIndex>(fid),
      pinocchio::LOCAL_WORLD_ALIGNED);
  linear = a.linear();
  angular = a.angular();
}

void Robot::com_drift(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v,
                      Vec3& a) {
  pinocchio::centerOfMass(impl_->model, impl_->data, q, v, impl_->zero);
  a = impl_->data.acom[0];
}

void Robot::inertia(const Eigen::Ref<const Vec>& q, Mat& M) {
  pinocchio::crba(impl_->model, impl_->dyn, q);
  M = impl_->dyn.M;
  M.triangularView<Eigen::StrictlyLower>() = M.transpose();  // CRBA fills the upper part
}

void Robot::dynamics(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& v,
                     Mat& M, Vec& h) {
  inertia(q, M);
  h = pinocchio::nonLinearEffects(impl_->model, impl_->dyn, q, v);
}

const Mat3& Robot::rotation(int fid) const {
  return impl_->kin->oMf[static_cast<std::size_t>(fid)].rotation();
}

const Vec3& Robot::translation(int fid) const {
  return impl_->kin->oMf[static_cast<std::size_t>(fid)].translation();
}

void Robot::com_jacobian(Eigen::Ref<Mat> J, Vec3& c) const {
  J = pinocchio::jacobianCenterOfMass(impl_->model, impl_->data, false);
  c = impl_->data.com[0];
}

void Robot::frame_jacobian(int fid, Axes axes, Eigen::Ref<Mat6X> J) const {
  J.setZero();
  pinocchio::getFrameJacobian(
      impl_->model, *impl_->kin, static_cast<pinocchio::FrameIndex>(fid),
      axes == Axes::base ? pinocchio::LOCAL_WORLD_ALIGNED : pinocchio::LOCAL, J);
}

void Robot::integrate(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& dq,
                      Eigen::Ref<Vec> out) const {
  pinocchio::integrate(impl_->model, q, dq, out);
}

bool se3_parts(void* py_object, Mat3** rotation, Vec3** translation) {
  namespace bp = boost::python;
  bp::object obj{bp::handle<>(bp::borrowed(static_cast<PyObject*>(py_object)))};
  bp::extract<pinocchio::SE3&> se3(obj);
  if (!se3.check()) return false;
  pinocchio::SE3& T = se3();
  *rotation = &T.rotation();
  *translation = &T.translation();
  return true;
}

}  // namespace qpik
