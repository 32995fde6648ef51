// nanobind module qpik._compiled: the compiled control step, seen from Python.
#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "robot.hpp"

namespace nb = nanobind;
using namespace nb::literals;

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
      .def("update", &qpik::Robot::update, "q"_a.noconvert())
      .def("translation", [](const qpik::Robot& r, int f) { return qpik::Vec3(r.translation(f)); })
      .def("jacobian", [](const qpik::Robot& r, int f) {
        qpik::Mat6X J(6, r.nv());
        r.frame_jacobian(f, qpik::Axes::base, J);
        return J;
      });
}
