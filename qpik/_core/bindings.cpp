// nanobind module qpik._compiled: the compiled control step, seen from Python.
#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "hierarchy.hpp"
#include "robot.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

std::vector<std::string> status_names(const std::vector<qpik::Status>& s) {
  std::vector<std::string> out;
  for (auto x : s) out.emplace_back(qpik::status_name(x));
  return out;
}

}  // namespace

NB_MODULE(_compiled, m) {
  m.attr("pinocchio_version") = QPIK_PINOCCHIO_VERSION;

  nb::class_<qpik::Robot>(m, "Robot")
      .def(nb::init<const std::string&, const std::vector<std::string>&,
                    const std::vector<double>&>(),
           "urdf_xml"_a, "locked_names"_a, "locked_values"_a)
      .def_prop_ro("nq", &qpik::Robot::nq)
      .def_prop_ro("nv", &qpik::Robot::nv)
      .def("joint_names", &qpik::Robot::joint_names)
      .def("frame_names", &qpik::Robot::frame_names)
      .def("find_frame", &qpik::Robot::find_frame)
      .def("lower_position_limit", &qpik::Robot::lower_position_limit)
      .def("upper_position_limit", &qpik::Robot::upper_position_limit)
      .def("velocity_limit", &qpik::Robot::velocity_limit)
      .def("update", &qpik::Robot::update, "q"_a.noconvert())
      .def("translation", [](const qpik::Robot& r, int f) { return qpik::Vec3(r.translation(f)); })
      .def("rotation", [](const qpik::Robot& r, int f) { return qpik::Mat3(r.rotation(f)); })
      .def("jacobian", [](const qpik::Robot& r, int f, bool local) {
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
      .def_rw("tikhonov", &qpik::HierarchyParams::tikhonov);

  nb::class_<qpik::Hierarchy>(m, "Hierarchy")
      .def(nb::init<int, const std::vector<int>&, const qpik::Mat&,
                    const qpik::HierarchyParams&>(),
           "n"_a, "dims"_a, "W"_a, "params"_a)
      .def("solve", [](qpik::Hierarchy& h, const std::vector<qpik::Mat>& J,
                       const std::vector<qpik::Vec>& p, const std::vector<qpik::Vec>& w,
                       const qpik::Vec& lo, const qpik::Vec& up) {
        std::vector<qpik::WeightedLevel> lv(J.size());
        for (std::size_t k = 0; k < J.size(); ++k) lv[k] = {J[k], p[k]};
        qpik::HierarchyResult r;
        h.solve(lv, w, lo, up, r);
        nb::dict out;
        out["qdot"] = r.qdot;
        out["status"] = std::string(qpik::status_name(r.status));
        out["alpha"] = r.alpha;
        out["residuals"] = r.residuals;
        out["solver"] = r.solver;
        out["method_used"] = r.method_used;
        out["message"] = r.message;
        out["level_status"] = status_names(r.level_status);
        return out;
      }, "J"_a, "pdot"_a, "row_weights"_a, "lower"_a, "upper"_a);
}
