// The compiled twins of qpik/tasks/grasp.py: an object held at the fingertips, each
// fingertip asked to be where a rigid motion of the object puts its contact (3 rows), and
// for soft contacts its rotation about the contact normal (1 row), the reference being the
// object's pose and twist (stream_dim 6); and the grasp's shape, the fingertips' mutual
// distances.
#include <pinocchio/spatial.hpp>

#include <algorithm>
#include <utility>

#include "relative.hpp"
#include "tasks.hpp"

namespace qpik {
namespace {

class GraspTask : public Task {
 public:
  GraspTask(int nv, double gain_, std::vector<int> mask, std::vector<int> fids, bool soft)
      : Task((soft ? 4 : 3) * static_cast<int>(fids.size()), nv, gain_, std::move(mask)),
        fids_(std::move(fids)), soft_(soft), k_(static_cast<int>(fids_.size())),
        c_(Mat::Zero(k_, 3)), n_(Mat::Zero(k_, 3)), R_io_(static_cast<std::size_t>(k_)),
        J6_(6, nv) {
    stream_dim_ = 6;
  }

  // The object's target T_t, a 4x4 homogeneous matrix (16, row-major).
  void set_target_values(const double* v, int n) override {
    if (n != 16)
      throw std::invalid_argument("a grasp's target is a 4x4 homogeneous matrix");
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) R_t_(r, c) = v[4 * r + c];
      p_t_[r] = v[4 * r + 3];
    }
  }

  // The contacts c_i (3k), then for soft contacts each fingertip's rotation in the object
  // (9k, row-major) and its contact normal (3k), object coordinates
  // (GraspTask.twin_parameters).
  void set_parameters(const double* v, int n) override {
    const int want = soft_ ? 15 * k_ : 3 * k_;
    if (n != want)
      throw std::invalid_argument("a grasp of " + std::to_string(k_) + " fingertips takes " +
                                  std::to_string(want) + " parameters, got " +
                                  std::to_string(n));
    for (int i = 0; i < k_; ++i)
      for (int a = 0; a < 3; ++a) c_(i, a) = v[3 * i + a];
    if (!soft_) return;
    for (int i = 0; i < k_; ++i) {
      Mat3& R = R_io_[static_cast<std::size_t>(i)];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) R(r, c) = v[3 * k_ + 9 * i + 3 * r + c];
      for (int a = 0; a < 3; ++a) n_(i, a) = v[12 * k_ + 3 * i + a];
    }
  }

  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>&, double t) override {
    R_ = R_t_;
    p_ = p_t_;
    if (trajectory.active()) {  // the object's target moved by the offset (grasp.py)
      trajectory.eval(t, o6_, v6_);
      R_ = pinocchio::exp3(Vec3(o6_.tail<3>())) * R_t_;
      p_ = p_t_ + o6_.head<3>();
    }
    for (int i = 0; i < k_; ++i) {
      const int f = fids_[static_cast<std::size_t>(i)];
      robot.frame_jacobian(f, Axes::base, J6_);
      J_.middleRows(3 * i, 3) = J6_.topRows<3>();
      e_.segment<3>(3 * i) = R_ * Vec3(c_.row(i).transpose()) + p_ - robot.translation(f);
      if (soft_) {
        const Vec3 n = R_ * Vec3(n_.row(i).transpose());
        const Mat3 R_star = R_ * R_io_[static_cast<std::size_t>(i)];
        J_.row(3 * k_ + i).noalias() = n.transpose() * J6_.bottomRows<3>();
        e_[3 * k_ + i] =
            n.dot(pinocchio::log3(Mat3(R_star * robot.rotation(f).transpose())));
      }
    }
    if (trajectory.active()) twist_rows(v6_, ff_);
  }

 protected:
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>&,
                      const Eigen::Ref<const Vec>&) override {
    for (int i = 0; i < k_; ++i) {
      Vec3 lin, ang;
      robot.frame_drift(fids_[static_cast<std::size_t>(i)], lin, ang);
      drift_.segment<3>(3 * i) = lin;
      if (soft_) drift_[3 * k_ + i] = (R_ * Vec3(n_.row(i).transpose())).dot(ang);
    }
  }

  void feedforward_acceleration(const Robot&, double t) override {
    trajectory.acceleration(t, a6_);
    acceleration_rows(a6_, Vec3(v6_.tail<3>()), acc_ff_);
  }

  void stream_rows(const Robot&, const Vec& x, bool acceleration, Vec& out) const override {
    const Vec6 x6 = x.head<6>();
    if (!acceleration)
      twist_rows(x6, out);
    else
      acceleration_rows(x6, Vec3(sv_.segment<3>(3)), out);
  }

 private:
  // Gᵀ x of an object twist x = (v, ω) at the target of the last evaluate.
  void twist_rows(const Vec6& x, Vec& out) const {
    const Vec3 v = x.head<3>(), w = x.tail<3>();
    for (int i = 0; i < k_; ++i) {
      const Vec3 r = R_ * Vec3(c_.row(i).transpose());
      out.segment<3>(3 * i) = v + w.cross(r);
      if (soft_) out[3 * k_ + i] = (R_ * Vec3(n_.row(i).transpose())).dot(w);
    }
  }

  // The contacts' accelerations a + α × r + ω × (ω × r) (and n·α) for an object
  // acceleration x = (a, α) turning at ω.
  void acceleration_rows(const Vec6& x, const Vec3& w, Vec& out) const {
    const Vec3 a = x.head<3>(), alpha = x.tail<3>();
    for (int i = 0; i < k_; ++i) {
      const Vec3 r = R_ * Vec3(c_.row(i).transpose());
      out.segment<3>(3 * i) = a + alpha.cross(r) + w.cross(w.cross(r));
      if (soft_) out[3 * k_ + i] = (R_ * Vec3(n_.row(i).transpose())).dot(alpha);
    }
  }

  std::vector<int> fids_;
  bool soft_;
  int k_;
  Mat c_, n_;
  std::vector<Mat3> R_io_;
  Mat6X J6_;
  Mat3 R_t_ = Mat3::Identity(), R_ = Mat3::Identity();
  Vec3 p_t_ = Vec3::Zero(), p_ = Vec3::Zero();
  Vec6 o6_ = Vec6::Zero(), v6_ = Vec6::Zero(), a6_ = Vec6::Zero();
};

// The shape of a grasp (GraspShapeTask): the distances d_ij = ‖p_i − p_j‖ of
// grasp.py's shape_pairs held, J = u_ijᵀ (J_i,v − J_j,v).
class GraspShapeTask : public Task {
 public:
  GraspShapeTask(int nv, double gain_, std::vector<int> fids)
      : Task(pair_count(static_cast<int>(fids.size())), nv, gain_, {}), fids_(std::move(fids)),
        d0_(Vec::Zero(full_dim_)), Jv_(fids_.size(), Mat3X(3, nv)), J6_(6, nv),
        p_(fids_.size()), vel_(fids_.size()), a_(fids_.size()) {
    const int k = static_cast<int>(fids_.size());
    for (int i = 0; i < std::min(k, 4); ++i)
      for (int j = i + 1; j < std::min(k, 4); ++j) pairs_.emplace_back(i, j);
    for (int j = 4; j < k; ++j)
      for (int i = 0; i < 3; ++i) pairs_.emplace_back(i, j);
  }

  // 3k − 6 pairs (one for two fingertips): every pair of the first four, then each
  // further fingertip to the first three.
  static int pair_count(int k) { return k == 2 ? 1 : k == 3 ? 3 : 6 + 3 * (k - 4); }

  // The distances held, one per pair (GraspShapeTask.twin_parameters).
  void set_parameters(const double* v, int n) override {
    if (n != full_dim_)
      throw std::invalid_argument("a grasp's shape of " + std::to_string(fids_.size()) +
                                  " fingertips takes " + std::to_string(full_dim_) +
                                  " distances, got " + std::to_string(n));
    for (int i = 0; i < n; ++i) d0_[i] = v[i];
  }

  void evaluate(const Robot& robot, const Eigen::Ref<const Vec>&, double) override {
    for (std::size_t i = 0; i < fids_.size(); ++i) {
      robot.frame_jacobian(fids_[i], Axes::base, J6_);
      Jv_[i] = J6_.topRows<3>();
      p_[i] = robot.translation(fids_[i]);
    }
    for (std::size_t row = 0; row < pairs_.size(); ++row) {
      const auto [i, j] = pairs_[row];
      const auto a = static_cast<std::size_t>(i), b = static_cast<std::size_t>(j);
      const Vec3 d = p_[a] - p_[b];
      const double n = d.norm();
      const Vec3 u = d / n;
      const auto r = static_cast<Eigen::Index>(row);
      J_.row(r).noalias() = u.transpose() * Jv_[a];
      J_.row(r).noalias() -= u.transpose() * Jv_[b];
      e_[r] = d0_[r] - n;
    }
  }

 protected:
  // d/dt (uᵀ ḋ) at q̈ = 0: uᵀ d̈ + (‖ḋ‖² − (uᵀ ḋ)²)/‖d‖.
  void evaluate_drift(Robot& robot, const Eigen::Ref<const Vec>&,
                      const Eigen::Ref<const Vec>& v) override {
    for (std::size_t i = 0; i < fids_.size(); ++i) {
      Vec3 ang;
      robot.frame_drift(fids_[i], a_[i], ang);
      vel_[i] = Jv_[i] * v;
    }
    for (std::size_t row = 0; row < pairs_.size(); ++row) {
      const auto [i, j] = pairs_[row];
      const auto a = static_cast<std::size_t>(i), b = static_cast<std::size_t>(j);
      const Vec3 d = p_[a] - p_[b], dd = vel_[a] - vel_[b];
      const double n = d.norm();
      const Vec3 u = d / n;
      drift_[static_cast<Eigen::Index>(row)] =
          u.dot(a_[a] - a_[b]) + (dd.squaredNorm() - u.dot(dd) * u.dot(dd)) / n;
    }
  }

 private:
  std::vector<int> fids_;
  std::vector<std::pair<int, int>> pairs_;
  Vec d0_;
  std::vector<Mat3X> Jv_;
  Mat6X J6_;
  std::vector<Vec3> p_, vel_, a_;  // the fingertips' positions, velocities, drifts
};

}  // namespace

// ints: the fingertips' frame ids; the distances follow by set_parameters.
QPIK_REGISTER_TASK(grasp_shape, [](const Robot& robot,
                                   const TaskArgs& a) -> std::unique_ptr<Task> {
  if (a.ints.size() < 2 || !a.reals.empty())
    throw std::invalid_argument("grasp_shape task: expected at least two fingertip frame "
                                "ids, and no reals");
  std::vector<int> fids;
  for (std::size_t k = 0; k < a.ints.size(); ++k)
    fids.push_back(a.frame("grasp_shape", robot, k));
  return std::make_unique<GraspShapeTask>(robot.nv(), a.gain, std::move(fids));
});

// ints: soft contacts (0/1), then the fingertips' frame ids; the contacts follow by
// set_parameters, the object's target by set_target_values.
QPIK_REGISTER_TASK(grasp, [](const Robot& robot, const TaskArgs& a) -> std::unique_ptr<Task> {
  if (a.ints.size() < 3 || !a.reals.empty())
    throw std::invalid_argument("grasp task: expected the soft flag and at least two "
                                "fingertip frame ids, and no reals");
  std::vector<int> fids;
  for (std::size_t k = 1; k < a.ints.size(); ++k) fids.push_back(a.frame("grasp", robot, k));
  return std::make_unique<GraspTask>(robot.nv(), a.gain, a.mask, std::move(fids),
                                     a.ints[0] != 0);
});

}  // namespace qpik
