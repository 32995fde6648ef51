// nanobind module qpik._compiled: the compiled control step, seen from Python.
#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/unique_ptr.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <stdexcept>

#include "collision.hpp"
#include "controller.hpp"
#include "hierarchy.hpp"
#include "ik.hpp"
#include "relative.hpp"
#include "robot.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

std::vector<std::string> status_names(const std::vector<qpik::Status>& s) {
  std::vector<std::string> out;
  for (auto x : s) out.emplace_back(qpik::status_name(x));
  return out;
}

// The configuration vector of a compiled step: float64, C-contiguous (no copy), size nq,
// finite; the same messages as qpik.checks.vector.
void check_q(const qpik::Robot& r, const Eigen::Ref<const qpik::Vec>& q) {
  if (q.size() == r.nv() && r.nv() != r.nq())
    throw std::invalid_argument("q must be a configuration of nq = " + std::to_string(r.nq()) +
                                " entries, got " + std::to_string(q.size()) +
                                ": that is nv, the size of a velocity");
  if (q.size() != r.nq())
    throw std::invalid_argument("q must have shape (" + std::to_string(r.nq()) +
                                ",), got shape (" + std::to_string(q.size()) + ",)");
  if (!q.allFinite()) throw std::invalid_argument("q contains NaN or inf");
  if (!r.normalized(q))
    throw std::invalid_argument("q is not a valid configuration: its unit quaternions and "
                                "(cos θ, sin θ) pairs must have norm 1");
}

// A 1-D, C-contiguous float64 array handed to a hot path, read through the buffer
// protocol: a numpy array exports it in a few tens of ns, where nanobind's ndarray caster
// goes through DLPack (a capsule per argument). Anything else is a TypeError, on which the
// Python caller takes its checked path (that converts, or explains).
class Buffer1D {
 public:
  Buffer1D(nb::handle obj, bool writable, const char* name) {
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj.ptr(), &view_, flags) != 0) {
      PyErr_Clear();
      throw nb::type_error((std::string(name) + " must be a contiguous float64 array").c_str());
    }
    const char* f = view_.format ? view_.format : "B";
    if (*f == '<' || *f == '=' || *f == '@') ++f;
    if (view_.ndim != 1 || view_.itemsize != 8 || f[0] != 'd' || f[1] != '\0') {
      PyBuffer_Release(&view_);
      throw nb::type_error((std::string(name) + " must be a 1-D float64 array").c_str());
    }
  }
  ~Buffer1D() { PyBuffer_Release(&view_); }
  Buffer1D(const Buffer1D&) = delete;
  Buffer1D& operator=(const Buffer1D&) = delete;
  Eigen::Index size() const { return static_cast<Eigen::Index>(view_.shape[0]); }
  double* data() const { return static_cast<double*>(view_.buf); }
  Eigen::Map<qpik::Vec> map() const { return {data(), size()}; }

 private:
  Py_buffer view_{};
};

// The values of a float64 array of any layout (1-D, or 2-D read row by row) into buf:
// what a task's generic target and stream setters take, without a copy on the Python side.
using Values = nb::ndarray<const double, nb::device::cpu>;
// An array the C++ fills in place (a called-back task's q and v).
using Buffer = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
int values_into(const Values& a, std::vector<double>& buf, const char* name) {
  if (a.ndim() == 0 || a.ndim() > 2)
    throw std::invalid_argument(std::string(name) + " must be a 1-D or 2-D array");
  const auto n = static_cast<int>(a.size());
  if (static_cast<int>(buf.size()) < n) buf.resize(static_cast<std::size_t>(n));
  const double* d = a.data();
  if (a.ndim() == 1) {
    for (int i = 0; i < n; ++i) buf[static_cast<std::size_t>(i)] = d[i * a.stride(0)];
  } else {
    const auto rows = static_cast<int>(a.shape(0)), cols = static_cast<int>(a.shape(1));
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c)
        buf[static_cast<std::size_t>(r * cols + c)] = d[r * a.stride(0) + c * a.stride(1)];
  }
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(buf[static_cast<std::size_t>(i)]))
      throw std::invalid_argument(std::string(name) + " contains NaN or inf");
  return n;
}

// A frame task's target from a pinocchio.SE3 (no array built), also copied into `mirror`,
// the Python task's own SE3.
void set_pose(qpik::Task& task, nb::handle target, nb::handle mirror) {
  qpik::Mat3 *R, *Rm;
  qpik::Vec3 *p, *pm;
  if (!qpik::se3_parts(target.ptr(), &R, &p) || !qpik::se3_parts(mirror.ptr(), &Rm, &pm))
    throw nb::type_error("target must be a pinocchio.SE3");
  if (!R->allFinite() || !p->allFinite())
    throw std::invalid_argument("target contains NaN or inf");
  double values[16] = {0.0};
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) values[4 * r + k] = (*R)(r, k);
    values[4 * r + 3] = (*p)[r];
  }
  values[15] = 1.0;
  task.set_target_values(values, 16);
  *Rm = *R;
  *pm = *p;
}

// The outcome of the last solve, read alike off a Controller and off its ResultSnapshot
// (qpik/solution.py reads either).
template <class C, class Class>
void result_properties(Class& cls) {
  cls.def_prop_ro("qdot", [](const C& c) { return qpik::Vec(c.result().qdot); })
      .def_prop_ro("qddot", [](const C& c) { return qpik::Vec(c.qddot()); })
      .def_prop_ro("tau", [](const C& c) { return qpik::Vec(c.tau()); })
      .def_prop_ro("status", [](const C& c) {
        return std::string(qpik::status_name(c.result().status));
      })
      .def_prop_ro("alpha", [](const C& c) { return c.result().alpha; })
      .def_prop_ro("residuals", [](const C& c) { return c.result().residuals; })
      .def_prop_ro("level_status", [](const C& c) {
        return status_names(c.result().level_status);
      })
      .def_prop_ro("inequality_status", [](const C& c) {
        return status_names(c.result().inequality_status);
      })
      .def_prop_ro("solver", [](const C& c) { return std::string(c.result().solver); })
      .def_prop_ro("method_used", [](const C& c) {
        return std::string(c.result().method_used);
      })
      .def_prop_ro("message", [](const C& c) { return c.result().message; })
      .def_prop_ro("lower", [](const C& c) { return qpik::Vec(c.lower()); })
      .def_prop_ro("upper", [](const C& c) { return qpik::Vec(c.upper()); })
      .def_prop_ro("timing", [](const C& c) { return c.timing(); })
      .def_prop_ro("solves", [](const C& c) { return c.solves(); })
      .def_prop_ro("closure_residual", [](const C& c) {
        return qpik::Vec(c.closure_residual());
      })
      .def_prop_ro("min_distance", [](const C& c) { return c.min_distance(); })
      .def_prop_ro("min_group", [](const C& c) { return c.min_group(); })
      .def_prop_ro("min_pair", [](const C& c) { return c.min_pair(); })
      .def_prop_ro("stalled", [](const C& c) {
        nb::list out;
        for (bool b : c.stalled()) out.append(b);
        return out;
      });
}

qpik::Trajectory trajectory(const std::string& kind, const std::vector<int>& comps,
                            const std::vector<double>& values, double duration,
                            double radius, double period, double amplitude, int component) {
  using K = qpik::Trajectory::Kind;
  qpik::Trajectory t;
  if (kind == "hold") t.kind = K::hold;
  else if (kind == "offset") t.kind = K::offset;
  else if (kind == "line") t.kind = K::line;
  else if (kind == "circle") t.kind = K::circle;
  else if (kind == "sine") t.kind = K::sine;
  else if (kind == "none") t.kind = K::none;
  else throw std::invalid_argument("unknown trajectory kind '" + kind + "'");
  t.comps = comps;
  t.values = values;
  t.duration = duration;
  t.radius = radius;
  t.period = period;
  t.amplitude = amplitude;
  t.component = component;
  return t;
}

}  // namespace

NB_MODULE(_compiled, m) {
  m.attr("pinocchio_version") = QPIK_PINOCCHIO_VERSION;
  m.attr("COMPILED_QP") = qpik::COMPILED_QP;
  // The constants both engines must share, by their Python names (tests/test_constants.py
  // holds every one to its twin in qpik/*.py), and the statuses of the C++ enum.
  {
    nb::dict k;
    k["singular.SIGMA0_RATIO"] = qpik::SIGMA0_RATIO;
    k["singular.STOP_RATIO"] = qpik::STOP_RATIO;
    k["singular.FREEZE_RATIO"] = qpik::FREEZE_RATIO;
    k["singular.ROW_TOL"] = qpik::ROW_TOL;
    k["singular.GAMMA_SKIP"] = qpik::GAMMA_SKIP;
    k["subspace.RELAX"] = qpik::RELAX;
    k["subspace.NULL_WEIGHT"] = qpik::NULL_WEIGHT;
    k["subspace.ROW_SLACK"] = qpik::ROW_SLACK;
    k["subspace.PROJECTED_ZERO"] = qpik::PROJECTED_ZERO;
    k["subspace.REQUEST_MET_TOL"] = qpik::REQUEST_MET_TOL;
    k["subspace.INEQUALITY_MOTION_WEIGHT"] = qpik::INEQUALITY_MOTION_WEIGHT;
    k["qp.ALPHA_MIN"] = qpik::ALPHA_MIN;
    k["qp.ALPHA_TOL"] = qpik::ALPHA_TOL;
    k["qp.ALPHA_EPS"] = qpik::ALPHA_EPS;
    k["qp.ALPHA_REG_SHARE"] = qpik::ALPHA_REG_SHARE;
    k["qp.ALPHA_EPS_RETRY"] = qpik::ALPHA_EPS_RETRY;
    k["qp.RANGE_TOL"] = qpik::RANGE_TOL;
    k["qp.ALPHA_BLEND"] = qpik::ALPHA_BLEND;
    k["qp.ALPHA_EPS_DAMPED"] = qpik::ALPHA_EPS_DAMPED;
    k["progress.STALL_WINDOW"] = qpik::STALL_WINDOW;
    k["progress.STALL_PROGRESS"] = qpik::STALL_PROGRESS;
    k["progress.BLOCKED_SHARE"] = qpik::BLOCKED_SHARE;
    k["closure.CLOSE_TOL"] = qpik::CLOSE_TOL;
    k["closure.CLOSE_ITERATIONS"] = qpik::CLOSE_ITERATIONS;
    k["closure.CLOSE_DAMPING"] = qpik::CLOSE_DAMPING;
    k["closure.SMALL_ANGLE"] = qpik::SMALL_ANGLE;
    const qpik::HierarchyParams defaults;
    k["hierarchy.DEFAULTS.damping"] = defaults.damping;
    k["hierarchy.DEFAULTS.threshold"] = defaults.threshold;
    k["hierarchy.DEFAULTS.regularization"] = defaults.regularization;
    k["hierarchy.DEFAULTS.rank_tol"] = defaults.rank_tol;
    k["hierarchy.DEFAULTS.tikhonov"] = defaults.tikhonov;
    m.attr("CONSTANTS") = k;
    nb::list statuses;
    for (auto st : {qpik::Status::optimal, qpik::Status::scaled, qpik::Status::least_squares,
                    qpik::Status::failed, qpik::Status::singular, qpik::Status::relaxed})
      statuses.append(qpik::status_name(st));
    m.attr("STATUSES") = statuses;
    // The compiled kinds of the built-in task types (Task.compiled_kind; a test holds
    // qpik's registry to them).
    nb::list kinds;
    for (const auto& kind : qpik::task_kinds()) kinds.append(kind);
    m.attr("TASK_KINDS") = kinds;
  }
  // The step's QP solver on its own (tests hold it to the Python backends).
  m.def("dual_qp", [](const qpik::Mat& H, const qpik::Vec& g, const qpik::Mat& C,
                      const qpik::Vec& c0, int max_iterations) {
    if (H.rows() != H.cols() || g.size() != H.rows() || C.cols() != H.rows() ||
        c0.size() != C.rows())
      throw std::invalid_argument("dual_qp: H (n x n), g (n), C (m x n), c0 (m) expected");
    qpik::DualActiveSetQP qp;
    qp.reset(static_cast<int>(H.rows()), static_cast<int>(C.rows()));
    if (max_iterations > 0) qp.set_max_iterations(max_iterations);
    qpik::Vec x(H.rows());
    const auto st = qp.solve(H, g, C, c0, x);
    return nb::make_tuple(std::string(qpik::qp_status_name(st)), x, qp.iterations());
  }, "H"_a, "g"_a, "C"_a, "c0"_a, "max_iterations"_a = 0);

  nb::class_<qpik::Robot>(m, "Robot")  // held by std::shared_ptr (controllers share it)
      .def(nb::init<const std::string&, const std::string&, const std::vector<std::string>&,
                    const std::vector<double>&>(),
           "urdf_xml"_a, "base"_a, "locked_names"_a, "locked_values"_a)
      .def_static("from_model", [](nb::handle model, const std::string& base) {
        return std::make_shared<qpik::Robot>(model.ptr(), base);
      }, "model"_a, "base"_a)
      .def("tangent_index", [](const qpik::Robot& r) { return r.tangent_index(); })
      .def_prop_ro("nq", &qpik::Robot::nq)
      .def_prop_ro("nv", &qpik::Robot::nv)
      .def("joint_names", &qpik::Robot::joint_names)
      .def("frame_names", &qpik::Robot::frame_names)
      .def("find_frame", &qpik::Robot::find_frame)
      .def("lower_position_limit", &qpik::Robot::lower_position_limit)
      .def("upper_position_limit", &qpik::Robot::upper_position_limit)
      .def("velocity_limit", &qpik::Robot::velocity_limit)
      .def("update", [](qpik::Robot& r, const Eigen::Ref<const qpik::Vec>& q) { r.update(q); },
           "q"_a.noconvert())
      // The Python robot's pinocchio.Data gets every update's kinematics too (kept alive
      // by this robot).
      .def("share_data", [](qpik::Robot& r, nb::handle data) { r.share_data(data.ptr()); },
           "data"_a, nb::keep_alive<1, 2>())
      .def_prop_ro("shares_data", &qpik::Robot::shares_data)
      .def("translation", [](qpik::Robot& r, int f) {
        r.fresh_frames();
        return qpik::Vec3(r.translation(f));
      })
      .def("rotation", [](qpik::Robot& r, int f) {
        r.fresh_frames();
        return qpik::Mat3(r.rotation(f));
      })
      .def("jacobian", [](qpik::Robot& r, int f, bool local) {
        r.fresh_frames();
        qpik::Mat6X J(6, r.nv());
        r.frame_jacobian(f, local ? qpik::Axes::local : qpik::Axes::base, J);
        return J;
      }, "fid"_a, "local"_a = false);

  // The hierarchy on plain matrices (qpik.solve_hierarchy's twin), for the equivalence
  // tests against the Python reference.
  nb::class_<qpik::HierarchyParams>(m, "HierarchyParams")
      .def(nb::init<>())
      .def_rw("nullspace", &qpik::HierarchyParams::nullspace)
      .def_rw("damping", &qpik::HierarchyParams::damping)
      .def_rw("threshold", &qpik::HierarchyParams::threshold)
      .def_rw("regularization", &qpik::HierarchyParams::regularization)
      .def_rw("rank_tol", &qpik::HierarchyParams::rank_tol)
      .def_rw("tikhonov", &qpik::HierarchyParams::tikhonov)
      .def_rw("step_damping", &qpik::HierarchyParams::step_damping);

  nb::class_<qpik::Hierarchy>(m, "Hierarchy")
      .def(nb::init<int, const std::vector<int>&, const qpik::Mat&,
                    const qpik::HierarchyParams&>(),
           "n"_a, "dims"_a, "W"_a, "params"_a)
      .def("solve", [](qpik::Hierarchy& h, const std::vector<qpik::Mat>& J,
                       const std::vector<qpik::Vec>& p, const std::vector<qpik::Vec>& w,
                       const qpik::Vec& lo, const qpik::Vec& up,
                       const std::vector<int>& ineq_levels, const std::vector<qpik::Mat>& G,
                       const std::vector<qpik::Vec>& hv) {
        std::vector<qpik::WeightedLevel> lv(J.size());
        for (std::size_t k = 0; k < J.size(); ++k) lv[k] = {J[k], p[k]};
        std::vector<qpik::Inequality> ineq;
        int rows = 0;
        for (std::size_t k = 0; k < G.size(); ++k) {
          ineq.push_back({ineq_levels[k], &G[k], &hv[k], static_cast<int>(hv[k].size())});
          rows += static_cast<int>(hv[k].size());
        }
        h.reserve_rows(rows);
        qpik::HierarchyResult r;
        h.solve(lv, w, lo, up, r, ineq);
        nb::dict out;
        out["qdot"] = r.qdot;
        out["status"] = std::string(qpik::status_name(r.status));
        out["alpha"] = r.alpha;
        out["residuals"] = r.residuals;
        out["solver"] = std::string(r.solver);
        out["method_used"] = std::string(r.method_used);
        out["message"] = r.message;
        out["level_status"] = status_names(r.level_status);
        out["inequality_status"] = status_names(r.inequality_status);
        return out;
      }, "J"_a, "pdot"_a, "row_weights"_a, "lower"_a, "upper"_a,
      "ineq_levels"_a = std::vector<int>(), "G"_a = std::vector<qpik::Mat>(),
      "h"_a = std::vector<qpik::Vec>());

  // Built on the C++ side (a factory, not __init__) so that a controller can take it over.
  nb::class_<qpik::CollisionGroup>(m, "CollisionGroup")
      .def_static("build", [](const qpik::Robot& robot,
                          const std::string& urdf_path,
                          const std::vector<std::string>& package_dirs,
                          const std::vector<std::string>& locked_names,
                          const std::vector<double>& locked_values,
                          const std::vector<std::string>& capsule_names,
                          const std::vector<int>& capsule_joints,
                          const std::vector<int>& capsule_frames,
                          const std::vector<qpik::Mat3>& capsule_R,
                          const std::vector<qpik::Vec3>& capsule_p,
                          const std::vector<double>& capsule_radius,
                          const std::vector<double>& capsule_length,
                          const std::vector<std::string>& shapes,
                          const std::vector<qpik::Vec>& sizes,
                          const std::vector<qpik::Mat3>& R, const std::vector<qpik::Vec3>& p,
                          const std::vector<qpik::Vec3>& v,
                          const std::vector<std::string>& meshes,
                          const std::vector<std::array<int, 3>>& pairs,
                          const std::vector<std::string>& geometry_names, double d_i,
                          double d_s, double xi, double margin, double gjk_tolerance,
                          int level) {
             std::vector<qpik::CapsuleSpec> caps;
             for (std::size_t k = 0; k < capsule_names.size(); ++k)
               caps.push_back({capsule_names[k], capsule_joints[k], capsule_frames[k],
                               capsule_R[k], capsule_p[k], capsule_radius[k],
                               capsule_length[k]});
             std::vector<qpik::ObstacleSpec> obs;
             for (std::size_t k = 0; k < shapes.size(); ++k)
               obs.push_back({shapes[k], sizes[k], R[k], p[k], v[k], meshes[k]});
             return std::make_unique<qpik::CollisionGroup>(
                 robot, urdf_path, package_dirs, locked_names, locked_values, caps, obs, pairs,
                 geometry_names, qpik::CollisionSettings{d_i, d_s, xi, margin, gjk_tolerance,
                                                         level});
           })
      .def("compute", [](qpik::CollisionGroup& g, qpik::Robot& robot,
                         const Eigen::Ref<const qpik::Vec>& q, double t) {
             check_q(robot, q);
             robot.update(q);
             const int m = g.compute(robot, t);
             return nb::make_tuple(qpik::Mat(g.G().topRows(m)), qpik::Vec(g.h().head(m)));
           }, "robot"_a, "q"_a.noconvert(), "t"_a)
      .def_prop_ro("min_distance", &qpik::CollisionGroup::min_distance)
      .def_prop_ro("min_pair", &qpik::CollisionGroup::min_pair);

  using qpik::Controller;
  nb::class_<qpik::Timing>(m, "Timing")
      .def_ro("kinematics", &qpik::Timing::kinematics)
      .def_ro("tasks", &qpik::Timing::tasks)
      .def_ro("solve", &qpik::Timing::solve)
      .def_ro("total", &qpik::Timing::total);

  auto snapshot = nb::class_<qpik::ResultSnapshot>(m, "ResultSnapshot");
  result_properties<qpik::ResultSnapshot>(snapshot);

  auto controller = nb::class_<Controller>(m, "Controller");
  result_properties<Controller>(controller);
  controller
      .def("__init__", [](Controller* self, std::shared_ptr<qpik::Robot> robot, double dt,
                          const qpik::Mat& W, const qpik::HierarchyParams& p, bool limits,
                          const qpik::Vec& q_min, const qpik::Vec& q_max,
                          const qpik::Vec& v_max, double gain, double margin,
                          const qpik::Vec& accel_max) {
             qpik::ControllerLimits lim{limits, q_min, q_max, v_max, accel_max, gain, margin};
             new (self) Controller(std::move(robot), dt, W, p, lim);
           },
           "robot"_a, "dt"_a, "W"_a, "params"_a, "limits"_a, "q_min"_a, "q_max"_a,
           "v_max"_a, "gain"_a, "margin"_a, "accel_max"_a)
      // Every built-in task type, by its registered kind (tasks.hpp: QPIK_REGISTER_TASK)
      // and the arguments it is built from (qpik's Task.twin_arguments).
      .def("add_task", [](Controller& c, const std::string& kind, int level, double weight,
                          double gain, std::vector<int> mask, std::vector<int> ints,
                          std::vector<double> reals) {
             qpik::TaskArgs args{gain, std::move(mask), std::move(ints), std::move(reals)};
             return c.add(qpik::make_task(kind, c.robot(), args), level, weight);
           }, "kind"_a, "level"_a, "weight"_a, "gain"_a, "mask"_a, "ints"_a, "reals"_a)
      // A closed mechanism's closure (its frame ids, S row-major) and passive velocity
      // coordinates: the closing step of step() (Controller::add_closing).
      .def("add_closing", [](Controller& c, std::vector<int> ints, std::vector<double> reals) {
             qpik::TaskArgs args{1.0, {}, std::move(ints), std::move(reals)};
             c.add_closing(qpik::make_task("closure", c.robot(), args));
           }, "ints"_a, "reals"_a)
      .def("set_passive", &Controller::set_passive, "passive"_a)
      .def("add_support", [](Controller& c, int level, int corners, double margin,
                             double gain, double dt) {
             c.add_support(std::make_unique<qpik::SupportPolygon>(c.robot().nv(), level,
                                                                  corners, margin, gain, dt));
           }, "level"_a, "corners"_a, "margin"_a, "gain"_a, "dt"_a)
      .def("set_support_polygon", [](Controller& c, int g, const qpik::Mat& A,
                                     const qpik::Vec& b) { c.support(g).set_polygon(A, b); })
      // A task written in Python (qpik/engine.py): `evaluate(t)` runs its _evaluate on the
      // configuration this copies into `q` and leaves J (row-major), e and ff in the arrays
      // given; `drift(t)` its drift at (q, v) and its trajectory's acceleration
      // (acceleration level). The arrays are the Python task's own and stay alive with the
      // callbacks; q and v are filled in place, so that a call creates no array (one made
      // per call cost 8.6k instructions, more than the rest of the callback).
      .def("add_callback", [](Controller& c, int level, double weight, double gain,
                              const std::vector<int>& mask, int full_dim, nb::object evaluate,
                              nb::object drift, Buffer q, Buffer v, Values J, Values e,
                              Values ff, Values dr, Values acc_ff, bool feedforward) {
             const int nv = c.robot().nv();
             if (static_cast<int>(J.size()) != full_dim * nv || J.ndim() != 2 ||
                 J.stride(1) != 1 || J.stride(0) != nv)
               throw std::invalid_argument("a Python task's J must be a C-contiguous "
                                           "full_dim x nv float64 array");
             for (const Values* a : {&e, &ff, &dr, &acc_ff})
               if (static_cast<int>(a->size()) != full_dim || a->stride(0) != 1)
                 throw std::invalid_argument("a Python task's buffers must be contiguous "
                                             "float64 arrays of full_dim entries");
             const int nq = c.robot().nq();
             if (static_cast<int>(q.size()) != nq || static_cast<int>(v.size()) != nv)
               throw std::invalid_argument("a Python task's q and v buffers must have nq "
                                           "and nv entries");
             // The arrays travel with the callbacks (kept alive by them).
             auto keep = std::make_shared<std::vector<nb::object>>(std::vector<nb::object>{
                 nb::cast(q), nb::cast(v), nb::cast(J), nb::cast(e), nb::cast(ff),
                 nb::cast(dr), nb::cast(acc_ff)});
             double *qp = q.data(), *vp = v.data();
             qpik::CallbackTask::Evaluate ev =
                 [evaluate, keep, qp, nq](const Eigen::Ref<const qpik::Vec>& qs, double t) {
                   Eigen::Map<qpik::Vec>(qp, nq) = qs;
                   evaluate(t);
                 };
             qpik::CallbackTask::Drift dv =
                 [drift, keep, qp, vp, nq, nv](const Eigen::Ref<const qpik::Vec>& qs,
                                               const Eigen::Ref<const qpik::Vec>& vs,
                                               double t) {
                   Eigen::Map<qpik::Vec>(qp, nq) = qs;
                   Eigen::Map<qpik::Vec>(vp, nv) = vs;
                   drift(t);
                 };
             return c.add(std::make_unique<qpik::CallbackTask>(
                              full_dim, nv, gain, mask, std::move(ev), std::move(dv), J.data(),
                              e.data(), ff.data(), dr.data(), acc_ff.data(), feedforward),
                          level, weight);
           }, "level"_a, "weight"_a, "gain"_a, "mask"_a, "full_dim"_a, "evaluate"_a,
           "drift"_a, "q"_a.noconvert(), "v"_a.noconvert(), "J"_a.noconvert(),
           "e"_a.noconvert(), "ff"_a.noconvert(), "drift_values"_a.noconvert(),
           "acc_ff"_a.noconvert(), "feedforward"_a)
      .def("set_callback_feedforward", [](Controller& c, int i, bool on) {
        auto* t = dynamic_cast<qpik::CallbackTask*>(&c.task(i));
        if (!t) throw std::invalid_argument("not a Python task");
        t->feedforward = on;
      })
      // A Python trajectory on any task: o(t), ȯ(t) = call(t) into the task's buffers,
      // ö(t) = acceleration(t).
      .def("set_trajectory_callback", [](Controller& c, int i, nb::object call,
                                         nb::object acceleration) {
        auto& tr = c.task(i).trajectory;
        const int n = c.task(i).full_dim();
        tr = qpik::Trajectory{};
        tr.kind = qpik::Trajectory::Kind::callback;
        tr.call = [call, n](double t, double* o, double* v) {
          nb::tuple ov = nb::cast<nb::tuple>(call(t));
          const auto oa = nb::cast<Values>(ov[0]), va = nb::cast<Values>(ov[1]);
          if (static_cast<int>(oa.size()) != n || static_cast<int>(va.size()) != n)
            throw std::invalid_argument("a trajectory's offset and velocity must have the "
                                        "task's " + std::to_string(n) + " components");
          for (int k = 0; k < n; ++k) {
            o[k] = oa.data()[k * oa.stride(0)];
            v[k] = va.data()[k * va.stride(0)];
          }
        };
        tr.call_acceleration = [acceleration, n](double t, double* a) {
          const auto aa = nb::cast<Values>(acceleration(t));
          if (static_cast<int>(aa.size()) != n)
            throw std::invalid_argument("a trajectory's acceleration must have the task's " +
                                        std::to_string(n) + " components");
          for (int k = 0; k < n; ++k) a[k] = aa.data()[k * aa.stride(0)];
        };
      }, "i"_a, "call"_a, "acceleration"_a)
      .def("set_gain", [](Controller& c, int i, double g) { c.task(i).gain = g; })
      // The parameters a task takes besides its target (Task.twin_parameters).
      .def("set_parameters", [](Controller& c, int i, const Values& values) {
        static thread_local std::vector<double> buf;
        const int n = values_into(values, buf, "parameters");
        c.task(i).set_parameters(buf.data(), n);
      }, "i"_a, "values"_a.noconvert())
      .def("set_trajectory", [](Controller& c, int i, const std::string& kind,
                                const std::vector<int>& comps,
                                const std::vector<double>& values, double duration,
                                double radius, double period, double amplitude,
                                int component) {
        c.task(i).trajectory =
            trajectory(kind, comps, values, duration, radius, period, amplitude, component);
      })
      // The controller takes the group over: the Python object is no longer usable.
      .def("add_collision", [](Controller& c, std::unique_ptr<qpik::CollisionGroup> g) {
             c.add_collision(std::move(g));
           }, "group"_a)
      .def("set_obstacle", [](Controller& c, int g, int o, const qpik::Vec3& p,
                              const qpik::Vec3& v) { c.collision(g).set_obstacle(o, p, v); })
      .def("snapshot", &Controller::snapshot)
      .def("value", [](Controller& c, int i) { return c.task(i).value(); })
      .def("finalize", &Controller::finalize)
      .def("solve", [](Controller& c, const Eigen::Ref<const qpik::Vec>& q, double t) {
             check_q(c.robot(), q);
             return qpik::Vec(c.solve(q, t));
           }, "q"_a.noconvert(), "t"_a)
      // solve's hot path from Python: qdot written into an array the caller allocated
      .def("solve_into", [](Controller& c, nb::handle q_obj, double t, nb::handle out_obj) {
             const Buffer1D qb(q_obj, false, "q"), ob(out_obj, true, "out");
             const Eigen::Map<const qpik::Vec> q(qb.data(), qb.size());
             check_q(c.robot(), q);
             if (ob.size() != c.robot().nv())
               throw std::invalid_argument("out must have shape (" +
                                           std::to_string(c.robot().nv()) + ",)");
             ob.map() = c.solve(q, t);
           }, "q"_a, "t"_a, "out"_a)
      // The hot path from Python: q_next written into an array the caller allocated
      // (numpy allocates a small array faster than a returned Eigen vector converts).
      .def("step_into", [](Controller& c, nb::handle q_obj, double t, nb::handle out_obj) {
             const Buffer1D qb(q_obj, false, "q"), ob(out_obj, true, "out");
             const Eigen::Map<const qpik::Vec> q(qb.data(), qb.size());
             check_q(c.robot(), q);
             if (ob.size() != q.size())
               throw std::invalid_argument("out must be a writeable contiguous float64 array "
                                           "of shape (" + std::to_string(q.size()) + ",)");
             if (ob.data() == qb.data())
               throw std::invalid_argument("out must not be q itself (the step reads q "
                                           "while it writes)");
             auto out = ob.map();
             c.step(q, t, out);
           }, "q"_a, "t"_a, "out"_a)
      .def("step", [](Controller& c, const Eigen::Ref<const qpik::Vec>& q, double t) {
             check_q(c.robot(), q);
             qpik::Vec out(q.size());
             c.step(q, t, out);
             return out;
           }, "q"_a.noconvert(), "t"_a)
      .def("set_acceleration", &Controller::set_acceleration, "tau_max"_a, "null_damping"_a)
      .def("set_inertia_weight", &Controller::set_inertia_weight)
      .def("set_curved", [](Controller& c, int i, bool curved) { c.task(i).curved = curved; })
      // The generic target of a task (Task.set_target): the values as the task takes them.
      .def("set_target", [](Controller& c, int i, const Values& target) {
        static thread_local std::vector<double> buf;
        const int n = values_into(target, buf, "target");
        c.task(i).set_target_values(buf.data(), n);
      }, "i"_a, "target"_a.noconvert())
      // A frame task's target as a pinocchio.SE3, also copied into `mirror` (the Python
      // task's own SE3): Task.set_target's fast path, one call and no array.
      .def("set_pose_target", [](Controller& c, int i, nb::handle target, nb::handle mirror) {
        set_pose(c.task(i), target, mirror);
      }, "i"_a, "target"_a, "mirror"_a)
      // ... and its streamed velocity and acceleration (1-D float64 arrays of the task's
      // stream_dim, finite, or None: zero; both None: none) in the same call; TypeError
      // for anything else, before anything is set (FrameTask.set_target's checked path).
      .def("set_pose_stream", [](Controller& c, int i, nb::handle target, nb::handle mirror,
                                 nb::handle velocity, nb::handle acceleration) {
        auto& task = c.task(i);
        const double* va[2] = {nullptr, nullptr};
        std::optional<Buffer1D> bufs[2];
        const nb::handle given[2] = {velocity, acceleration};
        const char* names[2] = {"velocity", "acceleration"};
        for (int k = 0; k < 2; ++k) {
          if (given[k].is_none()) continue;
          bufs[k].emplace(given[k], false, names[k]);
          // (a wrong size or a NaN: TypeError too, and the checked path names the task)
          if (bufs[k]->size() != task.stream_dim() || !bufs[k]->map().allFinite())
            throw nb::type_error("not a streamable feedforward");
          va[k] = bufs[k]->data();
        }
        set_pose(task, target, mirror);
        task.set_stream(va[0], va[1]);
      }, "i"_a, "target"_a, "mirror"_a, "velocity"_a.none(), "acceleration"_a.none())
      // The streamed velocity and acceleration (None: zero; both None: none).
      .def("set_stream", [](Controller& c, int i, std::optional<Values> v,
                            std::optional<Values> a) {
        static thread_local std::vector<double> bv, ba;
        auto& task = c.task(i);
        for (const auto* x : {&v, &a})
          if (*x && static_cast<int>((*x)->size()) != task.stream_dim())
            throw std::invalid_argument("a streamed velocity or acceleration has the task's "
                                        + std::to_string(task.stream_dim()) + " components");
        if (v) values_into(*v, bv, "velocity");
        if (a) values_into(*a, ba, "acceleration");
        task.set_stream(v ? bv.data() : nullptr, a ? ba.data() : nullptr);
      }, "i"_a, "velocity"_a.none(), "acceleration"_a.none())
      .def("set_error_limit", [](Controller& c, int i, double limit) {
        c.task(i).error_limit = limit;
      })
      .def("set_acceleration_gains", [](Controller& c, int i, double kp, double kd,
                                        bool asks_velocity) {
        auto& t = c.task(i);
        t.kp = kp;
        t.kd = kd;
        t.asks_velocity = asks_velocity;
      })
      .def("step_acceleration_into", [](Controller& c, const Eigen::Ref<const qpik::Vec>& q,
                                        const Eigen::Ref<const qpik::Vec>& v, double t,
                                        Eigen::Ref<qpik::Vec> q_out, Eigen::Ref<qpik::Vec> v_out) {
             check_q(c.robot(), q);
             if (v.size() != c.robot().nv() || !v.allFinite())
               throw std::invalid_argument("v must be " + std::to_string(c.robot().nv()) +
                                           " finite joint velocities");
             if (q_out.size() != q.size() || v_out.size() != v.size())
               throw std::invalid_argument("q_out and v_out must have q's and v's sizes");
             c.step_acceleration(q, v, t, q_out, v_out);
           }, "q"_a.noconvert(), "v"_a.noconvert(), "t"_a, "q_out"_a.noconvert(),
           "v_out"_a.noconvert())
      .def_prop_ro("n_levels", &Controller::n_levels)
      .def("reset_progress", &Controller::reset_progress)
      .def("level_jacobian", [](const Controller& c, int k) {
        return qpik::Mat(c.level_jacobian(k));
      })
      .def("level_pdot", [](const Controller& c, int k) { return qpik::Vec(c.level_pdot(k)); });

  // One attempt of position-level IK (qpik/position_ik.py's _descend): returns (outcome,
  // iterations, position error, orientation error) of the best iterate, written to out.
  nb::class_<qpik::Descent>(m, "Descent")
      .def(nb::init<int>(), "nq"_a)
      .def("run", [](qpik::Descent& d, Controller& c, const Eigen::Ref<const qpik::Vec>& q0,
                     int fid, const qpik::Mat3& R_t, const qpik::Vec3& p_t, double tol_position,
                     double tol_orientation, int stall_iterations, double stall_progress,
                     double span, int settle_iterations, double settle_step,
                     int max_iterations, double time_budget, Eigen::Ref<qpik::Vec> out) {
             check_q(c.robot(), q0);
             if (out.size() != q0.size()) throw std::invalid_argument("out must have q0's size");
             qpik::DescentSettings s{fid, R_t, p_t, tol_position, tol_orientation,
                                     stall_iterations, stall_progress, span, settle_iterations,
                                     settle_step, max_iterations, time_budget};
             const auto r = d.run(c, q0, s, out);
             return nb::make_tuple(std::string(qpik::outcome_name(r.outcome)), r.iterations,
                                   r.position_error, r.orientation_error);
           }, "controller"_a, "q0"_a.noconvert(), "fid"_a, "R_t"_a, "p_t"_a, "tol_position"_a,
           "tol_orientation"_a, "stall_iterations"_a, "stall_progress"_a, "span"_a,
           "settle_iterations"_a, "settle_step"_a, "max_iterations"_a, "time_budget"_a,
           "out"_a.noconvert());
}
