// The compiled twin of qpik/collision.py: one group of pairs (robot links with each
// other and with obstacles), their distances by Coal and one velocity-damper row per
// pair nearer than d_i,
//   nᵀ (J_a − J_b) qdot <= ξ (d − d_s − δ)/(d_i − d_s) + nᵀ v_obstacle.
// The pairs, the capsules and the obstacles are chosen by the Python layer (SRDF,
// adjacency, the home configuration); this class builds the same geometry with the same
// Pinocchio and Coal calls and evaluates it at every step. Coal stays behind Impl.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "robot.hpp"

namespace qpik {

struct CapsuleSpec {  // a manifest capsule, placed on its joint (qpik.geometry._capsule)
  std::string name;
  int joint = 0, frame = 0;
  Mat3 R = Mat3::Identity();
  Vec3 p = Vec3::Zero();
  double radius = 0.0, length = 0.0;
};

struct ObstacleSpec {  // qpik.Obstacle: its coal shape, pose at t = 0 and velocity
  std::string shape;   // sphere, box, capsule, halfspace, mesh
  Eigen::VectorXd size;
  Mat3 R = Mat3::Identity();
  Vec3 position = Vec3::Zero(), velocity = Vec3::Zero();
  std::string mesh;
};

struct CollisionSettings {
  double d_i = 0.1, d_s = 0.02, xi = 0.5, margin = 0.0, gjk_tolerance = 1e-9;
  int level = 0;  // the cascade level the rows hold from
};

class CollisionGroup {
 public:
  // pairs: (a, b, obstacle) with b = -1 for an obstacle pair, obstacle = -1 for a self
  // pair; geometry_names: the reference's geometry objects, checked against this build.
  CollisionGroup(const Robot& robot, const std::string& urdf_path,
                 const std::vector<std::string>& package_dirs,
                 const std::vector<std::string>& locked_names,
                 const std::vector<double>& locked_values,
                 const std::vector<CapsuleSpec>& capsules,
                 const std::vector<ObstacleSpec>& obstacles,
                 const std::vector<std::array<int, 3>>& pairs,
                 const std::vector<std::string>& geometry_names,
                 const CollisionSettings& settings);
  ~CollisionGroup();
  CollisionGroup(const CollisionGroup&) = delete;
  CollisionGroup& operator=(const CollisionGroup&) = delete;

  // After robot.update(q): the rows at time t (qpik.collision.CollisionAvoidance.rows);
  // returns their number m (the first m rows of G() and h()).
  int compute(const Robot& robot, double t);
  const Mat& G() const;
  const Vec& h() const;
  int m() const;
  int level() const;
  int n_pairs() const;
  // The most rows compute() can return (a pair's row and its polytopes' vertex rows).
  int max_rows() const;
  // Obstacle o's position at t = 0 and velocity (Controller.move_obstacle).
  void set_obstacle(int o, const Vec3& position, const Vec3& velocity);
  // The nearest pair computed by the last compute() (index into the pairs, -1: none).
  double min_distance() const;
  int min_pair() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qpik
