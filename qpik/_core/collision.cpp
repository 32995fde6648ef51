// The compiled twin of qpik/collision.py (and of qpik/geometry.py's collision model);
// see collision.hpp.
#include "collision.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <coal/BVH/BVH_model.h>
#include <coal/distance.h>
#include <coal/shape/convex.h>
#include <coal/mesh_loader/loader.h>
#include <coal/shape/geometric_shapes.h>
#include <pinocchio/algorithm/geometry.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/multibody/geometry.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include "robot_impl.hpp"

namespace qpik {

namespace {

using GeometryPtr = std::shared_ptr<coal::CollisionGeometry>;

// A mesh as its convex hull (qpik.geometry.collision_model, qpik.obstacle).
GeometryPtr hull(const GeometryPtr& g) {
  auto bvh = std::dynamic_pointer_cast<coal::BVHModelBase>(g);
  if (!bvh) return g;
  bvh->buildConvexHull(true, "Qt");
  return bvh->convex;
}

pinocchio::GeometryModel robot_geometry(const std::string& urdf_path, const std::string& base,
                                        const std::vector<std::string>& package_dirs,
                                        const std::vector<std::string>& locked_names,
                                        const std::vector<double>& locked_values) {
  // qpik.geometry.geometry_model: the full model and its collision geometry, then the
  // same reduction as the robot's model.
  pinocchio::Model full = full_model(urdf_path, true, base);
  pinocchio::GeometryModel geom;
  pinocchio::urdf::buildGeom(full, urdf_path, pinocchio::COLLISION, geom, package_dirs);
  if (!locked_names.empty()) {
    std::vector<pinocchio::JointIndex> ids;
    const Eigen::VectorXd q_ref = locked_configuration(full, locked_names, locked_values, ids);
    pinocchio::Model reduced;
    pinocchio::GeometryModel reduced_geom;
    pinocchio::buildReducedModel(full, geom, ids, q_ref, reduced, reduced_geom);
    geom = reduced_geom;
  }
  for (auto& obj : geom.geometryObjects) obj.geometry = hull(obj.geometry);
  return geom;
}

GeometryPtr obstacle_geometry(const ObstacleSpec& o) {
  const auto& s = o.size;
  if (o.shape == "sphere") return std::make_shared<coal::Sphere>(s[0]);
  if (o.shape == "box") return std::make_shared<coal::Box>(2 * s[0], 2 * s[1], 2 * s[2]);
  if (o.shape == "capsule") return std::make_shared<coal::Capsule>(s[0], s[1]);
  if (o.shape == "halfspace")
    return std::make_shared<coal::Halfspace>(coal::Vec3s(s[0], s[1], s[2]), 0.0);
  if (o.shape == "mesh") {
    coal::MeshLoader loader;
    return hull(loader.load(o.mesh, coal::Vec3s(s[0], s[1], s[2])));
  }
  throw std::invalid_argument("unknown obstacle shape '" + o.shape + "'");
}

// Centre (in the shape's frame) and radius of a sphere around a shape.
struct Sphere {
  Vec3 c;
  double r;
};
Sphere bounding_sphere(coal::CollisionGeometry& g) {
  g.computeLocalAABB();
  return {g.aabb_center, g.aabb_radius};
}

}  // namespace

// A polytope's vertices farther than its nearest point by less than VERTEX_BAND (m) get
// rows too, at most MAX_VERTEX_ROWS per body and pair (collision.VERTEX_BAND).
constexpr double VERTEX_BAND = 0.02;
constexpr int MAX_VERTEX_ROWS = 8;  // one per tangent direction
constexpr double VERTEX_SAME = 1e-9;
constexpr double VERTEX_TIE = 1e-9;  // vertices this close to the extreme are tied
constexpr int TANGENT_DIRECTIONS[8][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1},
                                          {1, 1}, {-1, -1}, {1, -1}, {-1, 1}};

// An orthonormal basis of the plane normal to the unit vector n (collision.tangents).
void tangents(const Vec3& n, Vec3& t1, Vec3& t2) {
  int k = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(n[i]) < std::abs(n[k])) k = i;
  t1 = n.cross(Vec3::Unit(k));
  t1 = t1 / std::sqrt(t1.dot(t1));
  t2 = n.cross(t1);
}

// The vertices of a box or a convex hull in its own frame (empty: a smooth shape), in
// collision._polytope_vertices' order.
std::vector<Vec3> polytope_vertices(const coal::CollisionGeometry& g) {
  std::vector<Vec3> out;
  if (const auto* box = dynamic_cast<const coal::Box*>(&g)) {
    const Vec3 h = box->halfSide;
    for (double sx : {-1.0, 1.0})
      for (double sy : {-1.0, 1.0})
        for (double sz : {-1.0, 1.0}) out.emplace_back(sx * h[0], sy * h[1], sz * h[2]);
  } else if (const auto* cvx = dynamic_cast<const coal::ConvexBase*>(&g)) {
    const auto& pts = *cvx->points;
    for (unsigned k = 0; k < cvx->num_points; ++k) out.emplace_back(pts[k]);
  }
  return out;
}

struct CollisionGroup::Impl {
  pinocchio::GeometryModel geom;
  pinocchio::GeometryData gdata{pinocchio::GeometryModel()};
  std::vector<GeometryPtr> obstacles;
  std::vector<ObstacleSpec> specs;
  std::vector<Sphere> spheres, obstacle_spheres;
  std::vector<std::vector<Vec3>> vertices;  // per robot geometry (empty: smooth)
  std::vector<Vec3> world;                  // a geometry's vertices in the base frame
  std::vector<double> vdist;
  std::vector<int> order;
  std::vector<std::array<int, 3>> pairs;
  CollisionSettings s;
  coal::DistanceRequest request;
  std::vector<double> lower;
  std::vector<char> near;
  Mat G, J6, Jp;
  Vec h, row;
  int m = 0, min_pair = -1;
  double min_distance = std::numeric_limits<double>::infinity();

  // The velocity of a point fixed to a geometry's link: J_v − [p − o_j]× J_ω (3 x nv).
  void point_jacobian(const pinocchio::Model& model, pinocchio::Data& data, int g,
                      const Vec3& p) {
    const auto j = geom.geometryObjects[static_cast<std::size_t>(g)].parentJoint;
    if (j == 0) {
      Jp.setZero();
      return;
    }
    J6.setZero();
    pinocchio::getJointJacobian(model, data, j, pinocchio::LOCAL_WORLD_ALIGNED, J6);
    const Vec3 r = p - data.oMi[j].translation();
    Jp = J6.topRows(3);
    // −[r]× J_ω, row by row
    Jp.row(0) -= r[1] * J6.row(5) - r[2] * J6.row(4);
    Jp.row(1) -= r[2] * J6.row(3) - r[0] * J6.row(5);
    Jp.row(2) -= r[0] * J6.row(4) - r[1] * J6.row(3);
  }

  // One damper row, nᵀ(J_a(pa) − J_b(pb)) qdot <= ξ(dist − d_s − δ)/(d_i − d_s) + nᵀv.
  void add_row(const pinocchio::Model& model, pinocchio::Data& data, std::size_t k,
               const Vec3& normal, const Vec3& pa, const Vec3& pb, double dist,
               double scale) {
    const auto& p = pairs[k];
    point_jacobian(model, data, p[0], pa);
    row.noalias() = Jp.transpose() * normal;
    double rhs = scale * (dist - s.d_s - s.margin);
    if (p[1] >= 0) {
      point_jacobian(model, data, p[1], pb);
      row.noalias() -= Jp.transpose() * normal;
    } else {
      rhs += normal.dot(specs[static_cast<std::size_t>(p[2])].velocity);
    }
    G.row(m) = row.transpose();
    h[m] = rhs;
    ++m;
  }

  pinocchio::SE3 obstacle_placement(std::size_t o, double t) const {
    const auto& sp = specs[o];
    return pinocchio::SE3(sp.R, sp.position + t * sp.velocity);
  }

  double lower_bound(std::size_t k, double t) const {
    const auto& p = pairs[k];
    const auto& A = gdata.oMg[static_cast<std::size_t>(p[0])];
    const Sphere& sa = spheres[static_cast<std::size_t>(p[0])];
    const Vec3 ca = A.rotation() * sa.c + A.translation();
    Vec3 cb;
    double rb;
    if (p[1] >= 0) {
      const auto& B = gdata.oMg[static_cast<std::size_t>(p[1])];
      const Sphere& sb = spheres[static_cast<std::size_t>(p[1])];
      cb = B.rotation() * sb.c + B.translation();
      rb = sb.r;
    } else {
      const auto o = static_cast<std::size_t>(p[2]);
      if (specs[o].shape == "halfspace") return -std::numeric_limits<double>::infinity();
      const auto M = obstacle_placement(o, t);
      cb = M.rotation() * obstacle_spheres[o].c + M.translation();
      rb = obstacle_spheres[o].r;
    }
    return (ca - cb).norm() - sa.r - rb;
  }
};

CollisionGroup::CollisionGroup(const Robot& robot, const std::string& urdf_path,
                               const std::vector<std::string>& package_dirs,
                               const std::vector<std::string>& locked_names,
                               const std::vector<double>& locked_values,
                               const std::vector<CapsuleSpec>& capsules,
                               const std::vector<ObstacleSpec>& obstacles,
                               const std::vector<std::array<int, 3>>& pairs,
                               const std::vector<std::string>& geometry_names,
                               const CollisionSettings& settings)
    : impl_(std::make_unique<Impl>()) {
  auto& I = *impl_;
  I.geom = robot_geometry(urdf_path, robot.base(), package_dirs, locked_names, locked_values);
  for (const auto& c : capsules)
    I.geom.addGeometryObject(pinocchio::GeometryObject(
        c.name, static_cast<pinocchio::JointIndex>(c.joint),
        static_cast<pinocchio::FrameIndex>(c.frame), pinocchio::SE3(c.R, c.p),
        std::make_shared<coal::Capsule>(c.radius, c.length)));
  if (I.geom.geometryObjects.size() != geometry_names.size())
    throw std::invalid_argument("compiled collision model: " +
                                std::to_string(I.geom.geometryObjects.size()) +
                                " geometry objects, the reference has " +
                                std::to_string(geometry_names.size()));
  for (std::size_t k = 0; k < geometry_names.size(); ++k)
    if (I.geom.geometryObjects[k].name != geometry_names[k])
      throw std::invalid_argument("compiled collision model: geometry " + std::to_string(k) +
                                  " is '" + I.geom.geometryObjects[k].name +
                                  "', the reference's '" + geometry_names[k] + "'");
  I.gdata = pinocchio::GeometryData(I.geom);
  std::size_t most = 0;
  for (auto& obj : I.geom.geometryObjects) {
    I.spheres.push_back(bounding_sphere(*obj.geometry));
    I.vertices.push_back(polytope_vertices(*obj.geometry));
    most = std::max(most, I.vertices.back().size());
  }
  I.world.resize(most);
  I.vdist.resize(most);
  I.order.reserve(most);
  I.specs = obstacles;
  for (const auto& o : obstacles) {
    I.obstacles.push_back(obstacle_geometry(o));
    I.obstacle_spheres.push_back(bounding_sphere(*I.obstacles.back()));
  }
  const int n = robot.nv();
  for (const auto& p : pairs) {
    const int ng = static_cast<int>(geometry_names.size());
    const bool ok = p[0] >= 0 && p[0] < ng &&
                    (p[1] >= 0 ? p[1] < ng && p[2] < 0
                               : p[2] >= 0 && p[2] < static_cast<int>(obstacles.size()));
    if (!ok) throw std::invalid_argument("compiled collision model: a pair out of range");
  }
  I.pairs = pairs;
  I.s = settings;
  I.request.gjk_tolerance = settings.gjk_tolerance;
  I.lower.resize(pairs.size());
  I.near.resize(pairs.size());
  const auto rows = static_cast<Eigen::Index>(pairs.size() * (1 + 2 * MAX_VERTEX_ROWS));
  I.G = Mat::Zero(rows, n);
  I.h = Vec::Zero(rows);
  I.J6 = Mat::Zero(6, n);
  I.Jp = Mat::Zero(3, n);
  I.row = Vec::Zero(n);
  (void)robot;
}

CollisionGroup::~CollisionGroup() = default;

int CollisionGroup::compute(const Robot& robot, double t) {
  auto& I = *impl_;
  const auto& model = robot.impl_->model;
  auto& data = robot.impl_->data;
  pinocchio::updateGeometryPlacements(model, data, I.geom, I.gdata);
  // Broad phase (CollisionAvoidance.distances with within = d_i): pairs whose bounding
  // spheres are farther apart than d_i are not computed, except the one that may be
  // nearest.
  const std::size_t np = I.pairs.size();
  bool any = false;
  std::size_t best = 0;
  for (std::size_t k = 0; k < np; ++k) {
    I.lower[k] = I.lower_bound(k, t);
    I.near[k] = I.lower[k] < I.s.d_i;
    any = any || I.near[k];
    if (I.lower[k] < I.lower[best]) best = k;
  }
  if (np && !any) I.near[best] = 1;
  const double scale = I.s.xi / (I.s.d_i - I.s.d_s);
  I.m = 0;
  I.min_pair = -1;
  I.min_distance = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < np; ++k) {
    if (!I.near[k]) continue;
    const auto& p = I.pairs[k];
    const auto& A = I.gdata.oMg[static_cast<std::size_t>(p[0])];
    const coal::Transform3s ta(A.rotation(), A.translation());
    coal::DistanceResult res;
    double d;
    const auto* ga = I.geom.geometryObjects[static_cast<std::size_t>(p[0])].geometry.get();
    if (p[1] >= 0) {
      const auto& B = I.gdata.oMg[static_cast<std::size_t>(p[1])];
      d = coal::distance(ga, ta,
                         I.geom.geometryObjects[static_cast<std::size_t>(p[1])].geometry.get(),
                         coal::Transform3s(B.rotation(), B.translation()), I.request, res);
    } else {
      const auto M = I.obstacle_placement(static_cast<std::size_t>(p[2]), t);
      d = coal::distance(ga, ta, I.obstacles[static_cast<std::size_t>(p[2])].get(),
                         coal::Transform3s(M.rotation(), M.translation()), I.request, res);
    }
    if (d < I.min_distance) {
      I.min_distance = d;
      I.min_pair = static_cast<int>(k);
    }
    if (d >= I.s.d_i) continue;
    const Vec3 normal = res.normal;
    const Vec3 pa = res.nearest_points[0], pb = res.nearest_points[1];
    I.add_row(model, data, k, normal, pa, pb, d, scale);
    // the vertices of either body's polytope near its nearest point (CollisionAvoidance.rows)
    for (int side = 0; side < 2; ++side) {
      const int g = p[side];
      if (g < 0 || I.vertices[static_cast<std::size_t>(g)].empty()) continue;
      const double sign = side == 0 ? 1.0 : -1.0;
      const Vec3& point = side == 0 ? pa : pb;
      const auto& V = I.vertices[static_cast<std::size_t>(g)];
      const auto& M = I.gdata.oMg[static_cast<std::size_t>(g)];
      // the candidates within the band; of them the extreme one along each tangent
      // direction (CollisionAvoidance._vertex_rows), in index order
      I.order.clear();
      const double band = std::min(I.s.d_i, d + VERTEX_BAND);
      for (std::size_t v = 0; v < V.size(); ++v) {
        I.world[v] = M.rotation() * V[v] + M.translation();
        I.vdist[v] = d - sign * (I.world[v] - point).dot(normal);
        if (I.vdist[v] < band) I.order.push_back(static_cast<int>(v));
      }
      if (I.order.empty()) continue;
      Vec3 t1, t2;
      tangents(normal, t1, t2);
      int chosen[MAX_VERTEX_ROWS];
      int count = 0;
      for (const auto& ab : TANGENT_DIRECTIONS) {
        const Vec3 u = ab[0] * t1 + ab[1] * t2;
        double top = -std::numeric_limits<double>::infinity();
        for (int v : I.order)
          top = std::max(top, (I.world[static_cast<std::size_t>(v)] - point).dot(u));
        if (!(top > VERTEX_SAME)) continue;
        // vertices tied for the extreme: the nearest along the normal, then the first
        int best = -1;
        for (int v : I.order) {
          const auto vi = static_cast<std::size_t>(v);
          if ((I.world[vi] - point).dot(u) < top - VERTEX_TIE) continue;
          if (best < 0 || I.vdist[vi] < I.vdist[static_cast<std::size_t>(best)]) best = v;
        }
        if (std::find(chosen, chosen + count, best) == chosen + count) chosen[count++] = best;
      }
      // in index order (insertion: at most MAX_VERTEX_ROWS of them; GCC 12 takes
      // std::sort's 16-element threshold for an overrun of this array)
      for (int a = 1; a < count; ++a)
        for (int b = a; b > 0 && chosen[b - 1] > chosen[b]; --b) std::swap(chosen[b - 1], chosen[b]);
      for (int j = 0; j < count; ++j) {
        const auto v = static_cast<std::size_t>(chosen[j]);
        if (side == 0)
          I.add_row(model, data, k, normal, I.world[v], pb, I.vdist[v], scale);
        else
          I.add_row(model, data, k, normal, pa, I.world[v], I.vdist[v], scale);
      }
    }
  }
  return I.m;
}

const Mat& CollisionGroup::G() const { return impl_->G; }
const Vec& CollisionGroup::h() const { return impl_->h; }
int CollisionGroup::m() const { return impl_->m; }
int CollisionGroup::level() const { return impl_->s.level; }
int CollisionGroup::n_pairs() const { return static_cast<int>(impl_->pairs.size()); }
int CollisionGroup::max_rows() const { return static_cast<int>(impl_->G.rows()); }
void CollisionGroup::set_obstacle(int o, const Vec3& position, const Vec3& velocity) {
  if (o < 0 || o >= static_cast<int>(impl_->specs.size()))
    throw std::invalid_argument("set_obstacle: no obstacle " + std::to_string(o));
  impl_->specs[static_cast<std::size_t>(o)].position = position;
  impl_->specs[static_cast<std::size_t>(o)].velocity = velocity;
}
double CollisionGroup::min_distance() const { return impl_->min_distance; }
int CollisionGroup::min_pair() const { return impl_->min_pair; }

}  // namespace qpik
