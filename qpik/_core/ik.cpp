// The compiled twin of qpik/position_ik.py's descent; see ik.hpp.
#include "ik.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace qpik {

const char* outcome_name(Outcome o) {
  switch (o) {
    case Outcome::converged: return "converged";
    case Outcome::stalled: return "stalled";
    case Outcome::timeout: return "timeout";
    case Outcome::exhausted: return "exhausted";
  }
  return "exhausted";
}

double rotation_angle(const Mat3& R) {
  const Vec3 w(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  return std::atan2(0.5 * w.norm(), 0.5 * (R.trace() - 1.0));
}

DescentResult Descent::run(Controller& c, const Eigen::Ref<const Vec>& q0,
                           const DescentSettings& s, Eigen::Ref<Vec> q_best) {
  using Clock = std::chrono::steady_clock;
  // A budget beyond a few years (an iteration budget alone: inf) is no deadline; the
  // conversion to the clock's integer ticks would overflow.
  const bool timed = s.time_budget < 1e8;
  const auto deadline =
      Clock::now() + (timed ? std::chrono::duration_cast<Clock::duration>(
                                  std::chrono::duration<double>(s.time_budget))
                            : Clock::duration::zero());
  const Robot& robot = c.robot();
  DescentResult out;
  double best = std::numeric_limits<double>::infinity(), ref = best;
  int since = 0, converged_at = -1;
  q_ = q0;
  q_best = q0;
  for (int it = 0; it < s.max_iterations; ++it) {
    c.step(q_, 0.0, next_);  // a trajectory is read at t = 0: IK solves for one instant
    out.iterations = it + 1;
    // The step's kinematics are at q_: its pose error costs no second pass.
    const double ep = (robot.translation(s.fid) - s.p_t).norm();
    const double eo = rotation_angle(s.R_t.transpose() * robot.rotation(s.fid));
    const double e = std::hypot(ep, eo);
    const bool within = ep <= s.tol_position && eo <= s.tol_orientation;
    if (within || (converged_at < 0 && e < best)) {
      best = e;
      q_best = q_;
      out.position_error = ep;
      out.orientation_error = eo;
    }
    if (within && converged_at < 0) converged_at = it;
    if (converged_at >= 0) {
      const double step = c.result().qdot.lpNorm<Eigen::Infinity>() * c.dt();
      if (s.settle_iterations == 0 || (within && step <= s.settle_step) ||
          it - converged_at >= s.settle_iterations) {
        out.outcome = Outcome::converged;
        return out;
      }
    } else if (std::isinf(ref) || ref - e > s.stall_progress * std::min(ref, s.span)) {
      ref = e;
      since = it;
    } else if (it - since >= s.stall_iterations) {
      out.outcome = Outcome::stalled;
      return out;
    }
    if (timed && Clock::now() >= deadline) {
      out.outcome = converged_at >= 0 ? Outcome::converged : Outcome::timeout;
      return out;
    }
    q_.swap(next_);
  }
  out.outcome = converged_at >= 0 ? Outcome::converged : Outcome::exhausted;
  return out;
}

}  // namespace qpik
