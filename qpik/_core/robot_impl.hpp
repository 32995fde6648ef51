// Robot::Impl: the Pinocchio model and data behind qpik::Robot, for the translation
// units that need them (robot.cpp, collision.cpp); everyone else sees robot.hpp only.
#pragma once

#include <pinocchio/multibody.hpp>

#include "robot.hpp"

namespace qpik {

struct Robot::Impl {
  pinocchio::Model model;
  pinocchio::Data data;
};

}  // namespace qpik
