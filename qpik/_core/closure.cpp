// The compiled twin of qpik/tasks/closure.py: a loop closure's rows S r of the residual
// r = [R_aᵀ (p_b − p_a); log3(R_aᵀ R_b)], with the exact Jacobian of closure.py.
#include <pinocchio/spatial.hpp>

#include "relative.hpp"
#include "tasks.hpp"

namespace qpik {
namespace {

class ClosureTask : public Task {
 public:
  ClosureTask(int nv, double gain_, int fid_a, int fid_b, const Mat& S)
      : Task(static_cast<int>(S.rows()), nv, gain_, {}), fid_a_(fid_a), fid_b_(fid_b), S_(S),
        S3_(S.leftCols<3>()), points_(S.rightCols<3>().isZero(0.0)),
        identity_(S.rows() == 3 && S3_.isIdentity(0.0)), Ja_(6, nv), Jb_(6, nv), Jr_(6, nv),
        tmp3_(3, nv), Jw_(3, nv), Jp_(3, nv) {}

  // J̇ v of S r at q̈ = 0 (closure.py's _evaluate_drift): the position rows the relative
  // twist's, the rotation rows Jlog3(R) Rᵀ ω̇ + Hlog3(R, w) w, w = Rᵀ ω.
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>&,
                      const Eigen::Ref<const Vec>& v) override {
    Vec3 la, aa, lb, ab;
    robot.frame_drift(fid_a_, la, aa);
    robot.frame_drift(fid_b_, lb, ab);
    const Vec6 rdd = relative_drift(la, aa, lb, ab, Ja_, Jb_, robot.rotation(fid_a_), d_, v);
    if (points_) {  // no rotation rows
      drift_.noalias() = S3_ * rdd.head<3>();
      return;
    }
    Vec6 full;
    full.head<3>() = rdd.head<3>();
    const Vec3 w = Jw_ * v;
    full.tail<3>().noalias() = Jlog_ * (R_.transpose() * rdd.tail<3>());
    const Vec3 log = r_.tail<3>();
    if (angle_ < SMALL_ANGLE) {  // (closure.hlog3_along)
      full.tail<3>() -= w.cross(log.cross(w)) / 6.0;
    } else {  // from evaluate's log3, not a second one from R
      Mat3 H = Mat3::Zero();  // (Hlog3 writes it; gcc cannot tell through its const_cast)
      pinocchio::Hlog3(angle_, log, w, H);
      full.tail<3>().noalias() += H * w;
    }
    drift_.noalias() = S_ * full;
  }

  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>& q, double t) override {
    evaluate_error(robot, q, t);
    const Mat3& Ra = robot.rotation(fid_a_);
    robot.frame_jacobian(fid_a_, Axes::base, Ja_);
    robot.frame_jacobian(fid_b_, Axes::base, Jb_);
    if (points_) {  // the points' rows alone: no relative rotation to differentiate
      if (identity_) {
        relative_translation_jacobian(Ja_, Jb_, Ra, d_, tmp3_, J_);
      } else {
        relative_translation_jacobian(Ja_, Jb_, Ra, d_, tmp3_, Jp_);
        J_.noalias() = S3_.lazyProduct(Jp_);
      }
      return;
    }
    relative_twist_jacobian(Ja_, Jb_, Ra, d_, tmp3_, Jr_);
    // the rotation rows of log3(R): Jlog3(R) times the relative angular velocity in
    // frame_b's axes, w = Rᵀ ω (ω in frame_a's axes)
    pinocchio::Jlog3(angle_, r_.tail<3>(), Jlog_);
    Jw_.noalias() = R_.transpose() * Jr_.bottomRows<3>();
    Jr_.bottomRows<3>().noalias() = Jlog_ * Jw_;
    J_.noalias() = S_.lazyProduct(Jr_);
  }

  bool frames(std::vector<int>& out) const override { return error_frames(out); }
  bool error_frames(std::vector<int>& out) const override {
    out.push_back(fid_a_);
    out.push_back(fid_b_);
    return true;
  }

  // e = −S r from the frames' placements alone (the closing's residual checks).
  void evaluate_error(const Robot& robot, const Eigen::Ref<const Vec>&, double) override {
    const Mat3& Ra = robot.rotation(fid_a_);
    d_ = robot.translation(fid_b_) - robot.translation(fid_a_);
    r_.head<3>().noalias() = Ra.transpose() * d_;
    if (points_) {
      e_.noalias() = -(S3_ * r_.head<3>());
      return;
    }
    R_.noalias() = Ra.transpose() * robot.rotation(fid_b_);
    r_.tail<3>() = pinocchio::log3(R_, angle_);
    e_.noalias() = -(S_ * r_);
  }

 private:
  int fid_a_, fid_b_;
  Mat S_, S3_;
  bool points_;    // S has no rotation rows (a point, a planar pin, a mask of rows 0-2)
  bool identity_;  // S = [I 0]: a point
  Mat6X Ja_, Jb_, Jr_;
  Mat3X tmp3_, Jw_, Jp_;
  Mat3 R_ = Mat3::Identity(), Jlog_ = Mat3::Identity();
  Vec6 r_ = Vec6::Zero();
  double angle_ = 0.0;  // |log3(R)|
  Vec3 d_ = Vec3::Zero();
};

}  // namespace

// ints: frame_a's and frame_b's ids; reals: S (k x 6, row-major).
QPIK_REGISTER_TASK(closure, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("closure", 2, -1);
  const int n = static_cast<int>(a.reals.size());
  if (n == 0 || n % 6 != 0 || n > 36)
    throw std::invalid_argument("closure task: S must be k x 6 (k in 1..6), got " +
                                std::to_string(n) + " values");
  const Mat S = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor>>(
      a.reals.data(), n / 6, 6);
  return std::make_unique<ClosureTask>(robot.nv(), a.gain, a.frame("closure", robot, 0),
                                       a.frame("closure", robot, 1), S);
});

}  // namespace qpik
