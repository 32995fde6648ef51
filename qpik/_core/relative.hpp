// The relative twist of two frames of one robot (twin of qpik/tasks/relative.py), shared
// by the relative tasks (relative.cpp) and the loop closures (closure.cpp).
#pragma once

#include <Eigen/Dense>

#include "robot.hpp"

namespace qpik {

using Mat3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

// Below this rotation angle (rad) a closure's drift takes Hlog3's series (closure.py's
// SMALL_ANGLE: Pinocchio's Hlog3 divides by 1 − cos θ).
constexpr double SMALL_ANGLE = 1e-3;

// The translation rows of frame f's twist relative to root r (root's axes),
// R_rᵀ (J_f,v − J_r,v + [d]× J_r,ω), d = p_f − p_r (d/dt R_rᵀ d = R_rᵀ (ḋ − ω_r × d)),
// from the frames' base-axes Jacobians; tmp: a 3 x nv buffer.
template <typename Out>
inline void relative_translation_jacobian(const Mat6X& Jr, const Mat6X& Jf, const Mat3& Rr,
                                          const Vec3& d, Mat3X& tmp, Out&& out) {
  tmp = Jf.topRows<3>() - Jr.topRows<3>();
  for (Eigen::Index k = 0; k < tmp.cols(); ++k)
    tmp.col(k) += d.cross(Vec3(Jr.block<3, 1>(3, k)));
  out.noalias() = Rr.transpose() * tmp;
}

// The whole relative twist's Jacobian (rows [v; ω] in root's axes):
// R_rᵀ [J_f,v − J_r,v + [d]× J_r,ω; J_f,ω − J_r,ω].
inline void relative_twist_jacobian(const Mat6X& Jr, const Mat6X& Jf, const Mat3& Rr,
                                    const Vec3& d, Mat3X& tmp, Mat6X& out) {
  relative_translation_jacobian(Jr, Jf, Rr, d, tmp, out.topRows<3>());
  tmp = Jf.bottomRows<3>() - Jr.bottomRows<3>();
  out.bottomRows<3>().noalias() = Rr.transpose() * tmp;
}

// J̇ v of that twist at q̈ = 0 (relative.py: relative_drift) from the frames' classical
// accelerations (base axes: a, α) and Jacobians:
// [R_rᵀ (d̈ − α_r × d − 2 ω_r × ḋ + ω_r × (ω_r × d)); R_rᵀ (α_f − α_r − ω_r × (ω_f − ω_r))].
inline Vec6 relative_drift(const Vec3& a_r, const Vec3& alpha_r, const Vec3& a_f,
                           const Vec3& alpha_f, const Mat6X& Jr, const Mat6X& Jf,
                           const Mat3& Rr, const Vec3& d, const Eigen::Ref<const Vec>& v) {
  const Vec3 w_r = Jr.bottomRows<3>() * v, w_f = Jf.bottomRows<3>() * v;
  const Vec3 dd = Jf.topRows<3>() * v - Jr.topRows<3>() * v;
  const Vec3 lin = a_f - a_r - alpha_r.cross(d) - 2.0 * w_r.cross(dd) + w_r.cross(w_r.cross(d));
  const Vec3 ang = alpha_f - alpha_r - w_r.cross(w_f - w_r);
  Vec6 out;
  out << Rr.transpose() * lin, Rr.transpose() * ang;
  return out;
}

}  // namespace qpik
