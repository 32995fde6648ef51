// Robot::Impl: the Pinocchio model and data behind qpik::Robot, for the translation
// units that need them (robot.cpp, collision.cpp); everyone else sees robot.hpp only.
#pragma once

#include <string>
#include <vector>

#include <pinocchio/multibody.hpp>

#include "robot.hpp"

namespace qpik {

// The URDF's model (text, or a file with `is_path`) with the root joint of `base`.
pinocchio::Model full_model(const std::string& urdf, bool is_path, const std::string& base);
// The configuration of `full` that locks `names` at `values` (qpik.robot.
// locked_configuration), and the locked joints' ids.
Eigen::VectorXd locked_configuration(const pinocchio::Model& full,
                                     const std::vector<std::string>& names,
                                     const std::vector<double>& values,
                                     std::vector<pinocchio::JointIndex>& ids);

struct Robot::Impl {
  pinocchio::Model model;
  pinocchio::Data data;
  pinocchio::Data dyn;  // M and h, apart from the kinematics (controller.py's _dyn)
  // The closing step's iterates (Robot::closing_data), apart from the step's kinematics,
  // and the Data that place(), jacobians(), rotation(), translation() and
  // frame_jacobian() read: data, or closing while the closing step runs.
  pinocchio::Data closing;
  pinocchio::Data* kin = &data;
  Eigen::VectorXd zero;  // q̈ = 0 for the drifts J̇ q̇
  // The Python robot's pinocchio.Data, given the step's kinematics after each update
  // (Robot::share_data), or nullptr.
  pinocchio::Data* shared = nullptr;
};

}  // namespace qpik
