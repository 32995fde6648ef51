// The compiled twin of qpik/support.py: the centre of mass kept over the support polygon
// A c_xy <= b, as rows A J_c,xy qdot <= γ (b − margin − A c_xy)/dt of an inequality group.
// The polygon is built by the Python layer from the contact frames at the first step.
#pragma once

#include <stdexcept>

#include "robot.hpp"

namespace qpik {

class SupportPolygon {
 public:
  // `corners`: the number of sole corners, which bounds the hull's edges.
  SupportPolygon(int nv, int level, int corners, double margin, double gain, double dt)
      : level_(level), corners_(corners), margin_(margin), k_(gain / dt),
        Jc_(Mat::Zero(3, nv)), nv_(nv) {}
  // The polygon's half-planes (rows of A unit outward normals); sizes the buffers.
  void set_polygon(const Mat& A, const Vec& b) {
    if (A.cols() != 2 || A.rows() != b.size() || A.rows() < 3 || A.rows() > corners_)
      throw std::invalid_argument("support polygon: A must be k x 2 and b of size k, "
                                  "3 <= k <= the number of corners");
    A_ = A;
    b_ = b;
    G_ = Mat::Zero(A.rows(), nv_);
    h_ = Vec::Zero(A.rows());
    Ac_ = Vec::Zero(A.rows());
  }
  int max_rows() const { return corners_; }  // a hull of k corners has at most k edges
  int level() const { return level_; }
  // The rows at the robot's updated kinematics; returns their number.
  int compute(const Robot& robot) {
    robot.com_jacobian(Jc_, c_);
    G_.noalias() = A_ * Jc_.topRows<2>();
    Ac_.noalias() = A_ * c_.head<2>();  // into its buffer: no allocation per step
    h_ = k_ * (b_.array() - margin_ - Ac_.array()).matrix();
    return static_cast<int>(b_.size());
  }
  const Mat& G() const { return G_; }
  const Vec& h() const { return h_; }
  const Vec3& com() const { return c_; }

 private:
  int level_, corners_;
  double margin_, k_;
  Mat A_, G_, Jc_;
  Vec b_, h_, Ac_;
  Vec3 c_ = Vec3::Zero();
  int nv_;
};

}  // namespace qpik
