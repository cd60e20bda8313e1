// sim_backend._kernel: the physics kernel (kernel.cpp, through kernel.h) as a Python extension
// module (nanobind), built with the package by CMakeLists.txt. kernel.py is its only user and
// keeps the Python API (Kernel, motor_fields, the errors); this file only moves arguments.
//
// Buffers: bind() takes the numpy arrays the kernel then reads and writes in place (float64,
// C order, never converted: a copy would be written instead of the caller's array). The Model
// holds references to them as long as they are bound, as kernel.Kernel does.
// Errors: a kernel call that fails raises RuntimeError with hk_last_error()'s message
// (kernel.py turns "not finite" into PlantDiverged and a failed model into KernelBuildError);
// a buffer of the wrong size raises ValueError before the kernel sees it.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <cstring>
#include <stdexcept>
#include <string>

#include "kernel.h"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

template <typename T>
using In = nb::ndarray<const T, nb::c_contig, nb::device::cpu>;
using Buf = nb::ndarray<double, nb::c_contig, nb::device::cpu>;

[[noreturn]] void fail() { throw std::runtime_error(hk_last_error()); }

int n_fields() {
  int n = 0;
  for (const char* c = hk_motor_fields(); *c; ++c) n += *c == ',';
  return n;
}

template <typename A>
void need(const A& a, size_t n, const char* what) {
  if (a.size() != n)
    throw nb::value_error((std::string("kernel: ") + what + " has " + std::to_string(a.size())
                           + " values, expected " + std::to_string(n)).c_str());
}

struct Model {
  void* h = nullptr;
  int nq = 0, nv = 0;
  bool bound = false;
  Buf q, v, motors, out;      // the bound buffers, referenced while bound

  Model(int nj, In<int> types, In<int> parents, In<double> placements, In<double> axes,
        In<double> inertias, In<double> armature, In<double> gravity, int foot_parent,
        In<double> foot_placement) {
    if (nj < 0) throw nb::value_error("kernel: negative joint count");
    const size_t n = (size_t)nj;
    need(types, n, "types");
    need(parents, n, "parents");
    need(placements, 12 * n, "placements");
    need(axes, 3 * n, "axes");
    need(inertias, 10 * n, "inertias");
    need(armature, n, "armature");          // every joint the kernel knows has one dof
    need(gravity, 3, "gravity");
    need(foot_placement, 12, "foot_placement");
    h = hk_new(nj, types.data(), parents.data(), placements.data(), axes.data(),
               inertias.data(), armature.data(), gravity.data(), foot_parent,
               foot_placement.data());
    if (!h) fail();
    nq = hk_nq(h);
    nv = hk_nv(h);
  }
  Model(const Model&) = delete;
  Model& operator=(const Model&) = delete;
  ~Model() { hk_free(h); }
};

}  // namespace

NB_MODULE(_kernel, m) {
  m.doc() = "The emulator's physics-rate kernel (kernel.cpp); use it through sim_backend.kernel.";
  m.def("motor_fields", [] { return std::string(hk_motor_fields()); },
        "The motor table's column names, comma-separated (kernel.cpp's MOTOR_FIELDS).");

  nb::class_<Model>(m, "Model", "One Pinocchio model rebuilt inside the kernel.")
      .def(nb::init<int, In<int>, In<int>, In<double>, In<double>, In<double>, In<double>,
                    In<double>, int, In<double>>(),
           "njoints"_a, "types"_a, "parents"_a, "placements"_a, "axes"_a, "inertias"_a,
           "armature"_a, "gravity"_a, "foot_parent"_a, "foot_placement"_a)
      .def_ro("nq", &Model::nq)
      .def_ro("nv", &Model::nv)
      .def("set_contact",
           [](Model& k, double k_ground, double c_ground, double mu, double b_ground,
              bool vector_space, bool hunt_crossley, double exponent, double alpha) {
             hk_set_contact(k.h, k_ground, c_ground, mu, b_ground, vector_space, hunt_crossley,
                            exponent, alpha);
           },
           "k"_a, "c"_a, "mu"_a, "b"_a, "vector_space"_a, "hunt_crossley"_a, "exponent"_a,
           "alpha"_a)
      .def("set_stops",
           [](Model& k, In<double> rows) {
             if (rows.size() % 5 != 0) throw nb::value_error("kernel: stops need 5 values a row");
             hk_set_stops(k.h, (int)(rows.size() / 5), rows.data());
           },
           "rows"_a)
      .def("bind",
           [](Model& k, Buf q, Buf v, Buf motors, Buf out) {
             need(q, (size_t)k.nq, "q");
             need(v, (size_t)k.nv, "v");
             const size_t nf = (size_t)n_fields();
             if (motors.ndim() != 2 || motors.shape(1) != nf)
               throw nb::value_error(("kernel: the motor table needs " + std::to_string(nf)
                                      + " columns (motor_fields())").c_str());
             if (out.size() < 4) throw nb::value_error("kernel: out needs 4 values");
             k.q = q; k.v = v; k.motors = motors; k.out = out;
             hk_bind(k.h, q.data(), v.data(), motors.data(), (int)motors.shape(0), out.data());
             k.bound = true;
           },
           "q"_a.noconvert(), "v"_a.noconvert(), "motors"_a.noconvert(), "out"_a.noconvert())
      // run and step_torque release the GIL while the kernel runs, as the ctypes calls did
      .def("run",
           [](Model& k, int n, double dt) {
             if (!k.bound) throw std::runtime_error("kernel: run before bind");
             int rc;
             {
               nb::gil_scoped_release unlocked;
               rc = hk_run(k.h, n, dt);
             }
             if (rc) fail();
           },
           "n"_a, "dt"_a, "n substeps, the bound motors driving the joints.")
      .def("step_torque",
           [](Model& k, In<double> tau, double dt) {
             if (!k.bound) throw std::runtime_error("kernel: step_torque before bind");
             need(tau, (size_t)k.nv, "tau");
             int rc;
             {
               nb::gil_scoped_release unlocked;
               rc = hk_step_torque(k.h, tau.data(), dt);
             }
             if (rc) fail();
           },
           "tau"_a, "dt"_a, "One substep with generalized torques tau, no motors.")
      .def("aba",
           [](Model& k, In<double> q, In<double> v, In<double> tau, Buf a) {
             need(q, (size_t)k.nq, "q");
             need(v, (size_t)k.nv, "v");
             need(tau, (size_t)k.nv, "tau");
             need(a, (size_t)k.nv, "a");
             if (hk_aba(k.h, q.data(), v.data(), tau.data(), a.data())) fail();
           },
           "q"_a, "v"_a, "tau"_a, "a"_a.noconvert(),
           "Forward dynamics into a (the self-check against pinocchio.aba).");
}
