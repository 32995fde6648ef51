// The compiled twin of qpik/tasks/relative.py: the pose of one frame in another's, rows
// [first, first + full_dim) of [p; rotation] in root's axes, split or log error.
#include <pinocchio/spatial.hpp>

#include "relative.hpp"
#include "tasks.hpp"

namespace qpik {
namespace {

class RelativeTask : public Task {
 public:
  RelativeTask(int nv, double gain_, std::vector<int> mask, int fid, int root, int first,
               int full_dim, bool log_error)
      : Task(full_dim, nv, gain_, std::move(mask)), fid_(fid), root_(root), first_(first),
        log_(log_error), Jr_(6, nv), Jf_(6, nv), Jd_(6, nv), J6_(6, nv), tmp3_(3, nv) {}

  // The target: T_t of frame in root, a 4x4 homogeneous matrix (16, row-major).
  void set_target_values(const double* v, int n) override {
    if (n != 16)
      throw std::invalid_argument("a relative task's target is a 4x4 homogeneous matrix");
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) R_t_(r, c) = v[4 * r + c];
      p_t_[r] = v[4 * r + 3];
    }
  }

  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>&, double t) override {
    const Mat3& Rr = robot.rotation(root_);
    d_ = robot.translation(fid_) - robot.translation(root_);
    R_ = Rr.transpose() * robot.rotation(fid_);
    const Vec3 p = Rr.transpose() * d_;
    Mat3 Rt = R_t_;
    Vec3 pt = p_t_;
    if (trajectory.active()) {  // the target moved by the offset (as a frame task's)
      trajectory.eval(t, o_, v_);
      off6_.setZero();
      off6_.segment(first_, full_dim_) = o_;
      if (first_ + full_dim_ > 3) Rt = pinocchio::exp3(Vec3(off6_.tail<3>())) * R_t_;
      pt = p_t_ + off6_.head<3>();
    }
    if (!log_) {  // e = [p_t − p; log3(R_t Rᵀ)], J the relative twist's rows
      robot.frame_jacobian(root_, Axes::base, Jr_);
      robot.frame_jacobian(fid_, Axes::base, Jf_);
      relative_twist_jacobian(Jr_, Jf_, Rr, d_, tmp3_, J6_);
      e6_.head<3>() = pt - p;
      e6_.tail<3>() = pinocchio::log3(Mat3(Rt * R_.transpose()));
    } else {  // r = log6(T_t⁻¹ T), J = Jlog6(T_t⁻¹ T) (J_f,body − Ad(T⁻¹) J_r,body), e = −r
      const pinocchio::SE3 T(R_, p), Tt(Rt, pt);
      Eigen::Matrix<double, 6, 6> Jlog = Eigen::Matrix<double, 6, 6>::Zero();
      pinocchio::Jlog6(Tt.actInv(T), Jlog);
      robot.frame_jacobian(fid_, Axes::local, Jf_);
      robot.frame_jacobian(root_, Axes::local, Jr_);
      const Eigen::Matrix<double, 6, 6> Ad = T.inverse().toActionMatrix();
      Jd_ = Jf_;
      Jd_.noalias() -= Ad * Jr_;
      J6_.noalias() = Jlog * Jd_;
      e6_ = pinocchio::log6(T.actInv(Tt)).toVector();
    }
    if (trajectory.active()) {
      Vec6 vel = Vec6::Zero();
      vel.segment(first_, full_dim_) = v_;
      if (log_) in_frame_axes(vel);
      ff_ = vel.segment(first_, full_dim_);
    }
    J_ = J6_.middleRows(first_, full_dim_);
    e_ = e6_.segment(first_, full_dim_);
  }

 protected:
  // J̇ v of the relative twist (split error: the Python layer refuses the log error at
  // acceleration level).
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>&,
                      const Eigen::Ref<const Vec>& v) override {
    Vec3 lr, ar, lf, af;
    robot.frame_drift(root_, lr, ar);
    robot.frame_drift(fid_, lf, af);
    const Vec6 full = relative_drift(lr, ar, lf, af, Jr_, Jf_, robot.rotation(root_), d_, v);
    drift_ = full.segment(first_, full_dim_);
  }

  // A streamed root-axes velocity into frame's axes for the log error (tasks/relative.py).
  void stream_rows(const Robot&, const Vec& x, bool acceleration, Vec& out) const override {
    if (!log_ || acceleration) {
      out = x;
      return;
    }
    Vec6 full = Vec6::Zero();
    full.segment(first_, full_dim_) = x;
    in_frame_axes(full);
    out = full.segment(first_, full_dim_);
  }

 private:
  void in_frame_axes(Vec6& x) const {
    x.head<3>() = (R_.transpose() * x.head<3>()).eval();
    x.tail<3>() = (R_.transpose() * x.tail<3>()).eval();
  }

  int fid_, root_, first_;
  bool log_;
  Mat3 R_t_ = Mat3::Identity(), R_ = Mat3::Identity();
  Vec3 p_t_ = Vec3::Zero(), d_ = Vec3::Zero();
  Mat6X Jr_, Jf_, Jd_, J6_;
  Mat3X tmp3_;
  Vec6 e6_ = Vec6::Zero(), off6_ = Vec6::Zero();
};

}  // namespace

// ints: frame's id, root's id, first row, full_dim, log error (0/1); the target follows by
// set_target_values.
QPIK_REGISTER_TASK(relative, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  a.expect("relative", 5, 0);
  const int first = a.ints[2], full = a.ints[3];
  if (first < 0 || full < 1 || first + full > 6)
    throw std::invalid_argument("relative task: rows [" + std::to_string(first) + ", " +
                                std::to_string(first + full) + ") are not rows of a pose");
  return std::make_unique<RelativeTask>(robot.nv(), a.gain, a.mask,
                                        a.frame("relative", robot, 0),
                                        a.frame("relative", robot, 1), first, full,
                                        a.ints[4] != 0);
});

}  // namespace qpik
