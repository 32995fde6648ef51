// The compiled twin of qpik/limits.py (velocity_bounds): joint position, velocity and
// acceleration limits as box bounds on qdot for one step of length dt.
#pragma once

#include <algorithm>

#include <Eigen/Core>

namespace qpik {

// lower = gain·(q_min + margin − q)/dt, upper = gain·(q_max − margin − q)/dt, both clipped
// to ±v_max; with accel_max (size > 0) intersected with qdot_prev ± accel_max·dt, where
// the position and velocity limits win if that would empty the interval.
inline void velocity_bounds(const Eigen::Ref<const Eigen::VectorXd>& q,
                            const Eigen::VectorXd& q_min, const Eigen::VectorXd& q_max,
                            const Eigen::VectorXd& v_max, double dt, double gain,
                            double margin, const Eigen::VectorXd& qdot_prev,
                            const Eigen::VectorXd& accel_max, Eigen::VectorXd& lo,
                            Eigen::VectorXd& up) {
  const double k = gain / dt;
  lo = (k * (q_min.array() + margin - q.array())).max(-v_max.array()).min(v_max.array());
  up = (k * (q_max.array() - margin - q.array())).max(-v_max.array()).min(v_max.array());
  if (accel_max.size() == 0) return;
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    // The velocity inside the position and velocity limits closest to qdot_prev.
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

}  // namespace qpik
