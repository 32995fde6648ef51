// The compiled twin of qpik/limits.py (velocity_bounds): joint position, velocity and
// acceleration limits as box bounds on qdot for one step of length dt.
#pragma once

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

namespace qpik {

// Intersect [lo, up] with qdot_prev ± accel_max·dt; where that empties it, the velocity
// inside [lo, up] closest to qdot_prev is the interval (limits.within_acceleration).
inline void within_acceleration(const Eigen::Ref<const Eigen::VectorXd>& qdot_prev,
                                const Eigen::VectorXd& accel_max, double dt,
                                Eigen::VectorXd& lo, Eigen::VectorXd& up) {
  for (Eigen::Index i = 0; i < lo.size(); ++i) {
    const double closest = std::min(std::max(qdot_prev[i], lo[i]), up[i]);
    const double l = std::max(lo[i], qdot_prev[i] - accel_max[i] * dt);
    const double u = std::min(up[i], qdot_prev[i] + accel_max[i] * dt);
    if (l > u) {  // the acceleration limit cannot be met: the position limits win
      lo[i] = up[i] = closest;
    } else {
      lo[i] = l;
      up[i] = u;
    }
  }
}

// lower = gain·(q_min + margin − q)/dt, upper = gain·(q_max − margin − q)/dt, both clipped
// to ±v_max; with accel_max (size > 0) intersected with qdot_prev ± accel_max·dt, where
// the position and velocity limits win if that would empty the interval.
inline void velocity_bounds(const Eigen::Ref<const Eigen::VectorXd>& q,
                            const Eigen::VectorXd& q_min, const Eigen::VectorXd& q_max,
                            const Eigen::VectorXd& v_max, double dt, double gain,
                            double margin, const Eigen::Ref<const Eigen::VectorXd>& qdot_prev,
                            const Eigen::VectorXd& accel_max, Eigen::VectorXd& lo,
                            Eigen::VectorXd& up) {
  const double k = gain / dt;
  lo = (k * (q_min.array() + margin - q.array())).max(-v_max.array()).min(v_max.array());
  up = (k * (q_max.array() - margin - q.array())).max(-v_max.array()).min(v_max.array());
  if (accel_max.size() == 0) return;
  within_acceleration(qdot_prev, accel_max, dt, lo, up);
}

// The largest next velocity from which braking at a in steps of dt stops within d
// (acceleration.braking_speed): u = d/(a dt²), n = ⌊(√(1 + 8u) − 1)/2⌋,
// q̇⁺ = a dt (u/(n + 1) + n/2).
inline double braking_speed(double d, double a, double dt) {
  const double u = std::max(d, 0.0) / (a * dt * dt);
  const double n = std::floor(0.5 * (std::sqrt(1.0 + 8.0 * u) - 1.0));
  return a * dt * (u / (n + 1.0) + 0.5 * n);
}

// Bounds on q̈ keeping q and q̇ inside their limits after q̇⁺ = q̇ + q̈ dt
// (acceleration.acceleration_bounds): the velocity bounds of q̇⁺ (gain 1 and the braking
// speed with accel_max, else the gain line), then (bound − q̇)/dt.
inline void acceleration_bounds(const Eigen::Ref<const Eigen::VectorXd>& q,
                                const Eigen::Ref<const Eigen::VectorXd>& v,
                                const Eigen::VectorXd& q_min, const Eigen::VectorXd& q_max,
                                const Eigen::VectorXd& v_max, double dt, double gain,
                                double margin, const Eigen::VectorXd& accel_max,
                                Eigen::VectorXd& lo, Eigen::VectorXd& up) {
  const bool braking = accel_max.size() > 0;
  velocity_bounds(q, q_min, q_max, v_max, dt, braking ? 1.0 : gain, margin, v,
                  Eigen::VectorXd(), lo, up);
  if (braking) {
    for (Eigen::Index i = 0; i < q.size(); ++i) {
      up[i] = std::min(up[i], braking_speed(q_max[i] - margin - q[i], accel_max[i], dt));
      lo[i] = std::max(lo[i], -braking_speed(q[i] - q_min[i] - margin, accel_max[i], dt));
    }
    within_acceleration(v, accel_max, dt, lo, up);
  }
  lo = (lo - v) / dt;
  up = (up - v) / dt;
}

}  // namespace qpik
