// The compiled twin of qpik/position_ik.py's descent: one attempt of position-level inverse
// kinematics, the control step iterated from a start configuration until the end
// effector is within tolerance of its target, the attempt stalls or the time runs out.
// The restarts, the choice of the best attempt and the status stay in Python.
#pragma once

#include <limits>

#include "controller.hpp"

namespace qpik {

struct DescentSettings {
  int fid = 0;  // the end-effector frame; the IK's frame task holds the same target
  Mat3 R_t = Mat3::Identity();
  Vec3 p_t = Vec3::Zero();
  double tol_position = 1e-6, tol_orientation = 1e-5;  // m, rad
  // Stalled: the best residual has not fallen by `stall_progress` of itself in
  // `stall_iterations` iterations (a local minimum, a limit lock).
  int stall_iterations = 6;
  double stall_progress = 0.1;
  // The residual stall_iterations iterations can remove at most (the target's error limit
  // times stall_iterations; inf: all of it): progress is stall_progress of the smaller of
  // it and the residual, so that a mobile base travelling at its bounded rate is not
  // stalled (position_ik._Spec.span).
  double span = std::numeric_limits<double>::infinity();
  // With lower levels: once within tolerance, go on until a step moves no joint by more
  // than `settle_step` or for `settle_iterations` more (0: stop at once).
  int settle_iterations = 0;
  double settle_step = 1e-6;
  int max_iterations = 1000;
  double time_budget = 5e-3;  // s, from the call
};

enum class Outcome { converged, stalled, timeout, exhausted };
const char* outcome_name(Outcome o);

struct DescentResult {
  Outcome outcome = Outcome::exhausted;
  int iterations = 0;
  double position_error = 0, orientation_error = 0;  // of q_best
};

// The angle of a rotation matrix, atan2(|vee(R − Rᵀ)|/2, (tr R − 1)/2): accurate at small
// and large angles alike (acos of the trace alone loses half the digits near zero).
double rotation_angle(const Mat3& R);

class Descent {
 public:
  explicit Descent(int nq) : q_(nq), next_(nq) {}
  // One attempt from q0; the best iterate goes to q_best (nq). No allocation.
  DescentResult run(Controller& c, const Eigen::Ref<const Vec>& q0, const DescentSettings& s,
                    Eigen::Ref<Vec> q_best);

 private:
  Vec q_, next_;
};

}  // namespace qpik
