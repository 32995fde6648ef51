// The compiled twin of qpik/robot.py; see robot.hpp.
#include "robot.hpp"

#include <stdexcept>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include "robot_impl.hpp"

namespace qpik {

namespace {

pinocchio::Model build(const std::string& urdf_xml, const std::vector<std::string>& names,
                       const std::vector<double>& values) {
  pinocchio::Model full;
  pinocchio::urdf::buildModelFromXML(urdf_xml, full);
  if (names.empty()) return full;
  // Same reduction as qpik.robot._lock: the neutral configuration with the locked joints
  // set to their values.
  Vec q_ref = pinocchio::neutral(full);
  std::vector<pinocchio::JointIndex> ids;
  for (std::size_t k = 0; k < names.size(); ++k) {
    if (!full.existJointName(names[k]))
      throw std::invalid_argument("locked joint '" + names[k] + "' is not in the model");
    const auto jid = full.getJointId(names[k]);
    q_ref[full.joints[jid].idx_q()] = values[k];
    ids.push_back(jid);
  }
  pinocchio::Model reduced;
  pinocchio::buildReducedModel(full, ids, q_ref, reduced);
  return reduced;
}

}  // namespace

Robot::Robot(const std::string& urdf_xml, const std::vector<std::string>& locked_names,
             const std::vector<double>& locked_values)
    : impl_(std::make_unique<Impl>()) {
  if (locked_names.size() != locked_values.size())
    throw std::invalid_argument("locked joint names and values differ in length");
  impl_->model = build(urdf_xml, locked_names, locked_values);
  const auto& m = impl_->model;
  if (m.nq != m.nv)
    throw std::invalid_argument("the compiled step supports 1-DoF joints only (nq == nv)");
  impl_->data = pinocchio::Data(m);
  revolute_.assign(static_cast<std::size_t>(m.nv), false);
  for (pinocchio::JointIndex j = 1; j < m.joints.size(); ++j) {
    const std::string kind = m.joints[j].shortname();
    // JointModelR{X,Y,Z}, JointModelRevoluteUnaligned; prismatic otherwise.
    const bool rev = kind.rfind("JointModelR", 0) == 0;
    revolute_[static_cast<std::size_t>(m.joints[j].idx_v())] = rev;
  }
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

void Robot::update(const Eigen::Ref<const Vec>& q) {
  pinocchio::computeJointJacobians(impl_->model, impl_->data, q);
  pinocchio::updateFramePlacements(impl_->model, impl_->data);
}

const Mat3& Robot::rotation(int fid) const {
  return impl_->data.oMf[static_cast<std::size_t>(fid)].rotation();
}

const Vec3& Robot::translation(int fid) const {
  return impl_->data.oMf[static_cast<std::size_t>(fid)].translation();
}

void Robot::frame_jacobian(int fid, Axes axes, Eigen::Ref<Mat6X> J) const {
  J.setZero();
  pinocchio::getFrameJacobian(
      impl_->model, impl_->data, static_cast<pinocchio::FrameIndex>(fid),
      axes == Axes::base ? pinocchio::LOCAL_WORLD_ALIGNED : pinocchio::LOCAL, J);
}

void Robot::integrate(const Eigen::Ref<const Vec>& q, const Eigen::Ref<const Vec>& dq,
                      Eigen::Ref<Vec> out) const {
  pinocchio::integrate(impl_->model, q, dq, out);
}

}  // namespace qpik
