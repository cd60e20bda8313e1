// The emulated leg's physics-rate loop: motor models, hard stops, ground, pinocchio::aba,
// semi-implicit Euler. The ONLY definition of what happens inside a control period (plant.py
// and motor.py document the equations and own everything else: firmware, frames, faults).
//
// Why C++: one substep is ~1 us here against ~10 us through Python (three Pinocchio calls and
// two motor models per 0.2 ms substep); the offline sweeps need >= 50x real time.
//
// Data: Python owns every buffer (numpy, float64, C order) and binds pointers once; a call
// only runs substeps. Motor table: one row of MOTOR_FIELDS doubles per motor; the column
// names are exported by hk_motor_fields() so Python never hard-codes an index. The hk_*
// functions (kernel.h) are bound to Python by _kernel_bindings.cpp (nanobind, the module
// sim_backend._kernel), built with the package (CMakeLists.txt): this file includes no Python.
//
// Build time: Pinocchio is header-only here, and its generic joint is a boost::variant over
// every joint type it has (25, the composite and mimic joints recursive): each algorithm is
// instantiated for each. The kernel builds only the eight types of kernel.py's JOINT_CODES, so
// its model is ModelTpl over the collection KernelJointsTpl below: the same joint models, the
// same algorithms, instantiated for eight types. g++ -O3 here: 25 s and 1.5 GB for this file
// against 106 s and 3.7 GB over the default collection (README: Installing).
// Pinocchio asks boost::get for a mimic joint that this collection does not have: relaxed
// get answers "not one" (nullptr), as it would for any non-mimic joint.
#define BOOST_VARIANT_USE_RELAXED_GET_BY_DEFAULT
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>

#include "kernel.h"

#include <cmath>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

namespace pin = pinocchio;

// The joint types the kernel builds (codes in hk_new, kernel.py's JOINT_CODES), as
// pinocchio::JointCollectionDefaultTpl names them.
template <typename _Scalar, int _Options>
struct KernelJointsTpl {
  typedef _Scalar Scalar;
  static constexpr int Options = _Options;

  typedef pin::JointModelRevoluteTpl<Scalar, Options, 0> JointModelRX;
  typedef pin::JointModelRevoluteTpl<Scalar, Options, 1> JointModelRY;
  typedef pin::JointModelRevoluteTpl<Scalar, Options, 2> JointModelRZ;
  typedef pin::JointModelPrismaticTpl<Scalar, Options, 0> JointModelPX;
  typedef pin::JointModelPrismaticTpl<Scalar, Options, 1> JointModelPY;
  typedef pin::JointModelPrismaticTpl<Scalar, Options, 2> JointModelPZ;
  typedef pin::JointModelRevoluteUnalignedTpl<Scalar, Options> JointModelRevoluteUnaligned;
  typedef pin::JointModelPrismaticUnalignedTpl<Scalar, Options> JointModelPrismaticUnaligned;
  typedef boost::variant<JointModelRX, JointModelRY, JointModelRZ, JointModelPX, JointModelPY,
                         JointModelPZ, JointModelRevoluteUnaligned, JointModelPrismaticUnaligned>
      JointModelVariant;

  typedef pin::JointDataRevoluteTpl<Scalar, Options, 0> JointDataRX;
  typedef pin::JointDataRevoluteTpl<Scalar, Options, 1> JointDataRY;
  typedef pin::JointDataRevoluteTpl<Scalar, Options, 2> JointDataRZ;
  typedef pin::JointDataPrismaticTpl<Scalar, Options, 0> JointDataPX;
  typedef pin::JointDataPrismaticTpl<Scalar, Options, 1> JointDataPY;
  typedef pin::JointDataPrismaticTpl<Scalar, Options, 2> JointDataPZ;
  typedef pin::JointDataRevoluteUnalignedTpl<Scalar, Options> JointDataRevoluteUnaligned;
  typedef pin::JointDataPrismaticUnalignedTpl<Scalar, Options> JointDataPrismaticUnaligned;
  typedef boost::variant<JointDataRX, JointDataRY, JointDataRZ, JointDataPX, JointDataPY,
                         JointDataPZ, JointDataRevoluteUnaligned, JointDataPrismaticUnaligned>
      JointDataVariant;
};

typedef pin::ModelTpl<double, 0, KernelJointsTpl> Model;
typedef pin::DataTpl<double, 0, KernelJointsTpl> Data;
typedef KernelJointsTpl<double, 0> Joints;

#define MOTOR_FIELDS(X)                                                                    \
  /* firmware -> physics (written by motor.py on frames and ticks) */                      \
  X(mode)            /* 0 off (no torque), 1 MIT law, 2 torque input, 3 pos+vel loop, 4 vel loop */ \
  X(kp) X(kd) X(p_des) X(v_des) X(t_ff)          /* MIT command, motor side */             \
  X(input_pos_rev) X(vel_ff_rev_s) X(input_vel_rev_s) X(torque_ff_Nm) /* ODrive inputs */  \
  X(pos_gain) X(vel_gain) X(vel_int_gain)        /* ODrive loop gains (rev units) */        \
  X(stuck) X(stuck_p) X(stuck_v)                 /* frozen encoder: flag, p, v */          \
  X(p_zero)                                      /* set-zero offset, motor side */         \
  /* constants (from the joint map and actuator catalogue) */                              \
  X(v_index)                                     /* the joint's coordinate in the model */  \
  X(p_per_q) X(p_at_q0) X(v_per_qdot) X(tau_per_t)                                         \
  X(inv_step) X(p_step) X(t_peak) X(alpha) X(fc) X(b) X(inv_veps)                          \
  X(kt_scale)        /* true torque constant / the catalogue's (the drive computes with the latter) */ \
  X(inv_kt) X(ke) X(r_ohm) X(v_supply)           /* A per N*m, V*s/rad, ohm, V (0: no limit) */ \
  X(vf_beta)         /* velocity filter: 0 exact, else the low-pass step on encoder differences */ \
  /* physics -> firmware (state, read by motor.py) */                                      \
  X(t_em) X(t_req) X(vel_integrator) X(tau) X(tau_em_joint)                                \
  X(i2_sum) X(t_abs_max) X(steps) X(q) X(qdot)                                            \
  X(v_est) X(p_raw_prev) X(tau_peak)             /* drive's velocity, last raw encoder, period's peak tau */

enum MotorField {
#define X(name) F_##name,
  MOTOR_FIELDS(X)
#undef X
  N_MOTOR_FIELDS
};

static const char* kFieldNames =
#define X(name) #name ","
    MOTOR_FIELDS(X)
#undef X
    ;

struct Stop { int index; double lo, hi, k, c; };

struct Kernel {
  Model model;
  Data data;
  Data::Matrix6x J;
  Eigen::VectorXd tau;
  int foot = -1;                 // frame id, -1: no ground contact
  bool vector_space = true;      // q + v dt is pin.integrate (1-dof revolute/prismatic joints)
  double k_ground = 0, c_ground = 0, mu = 0, b_ground = 0;
  int hunt_crossley = 0;         // 0: linear spring-damper (c_ground, N*s/m); 1: k d^n (1 + alpha d_dot)
  double exponent = 1.0, alpha = 0.0;
  std::vector<Stop> stops;
  // bound buffers (Python-owned)
  double* q = nullptr; double* v = nullptr;
  double* motors = nullptr; int n_motors = 0;
  double* out = nullptr;         // grf_x, grf_z, contact, the period's peak grf_z
  std::string error;
};

static thread_local std::string g_error;

extern "C" {

const char* hk_motor_fields() { return kFieldNames; }
const char* hk_last_error() { return g_error.c_str(); }

// Joint types (codes shared with kernel.py's JOINT_CODES): 1..3 revolute x/y/z, 4..6 prismatic
// x/y/z, 7 revolute about `axis`, 8 prismatic along `axis`.
// Per joint j (1-based, universe excluded): parents[j-1], placements[12*(j-1)..] (R row-major,
// then p), inertia[10*(j-1)..] (mass, lever xyz, I xx xy yy xz yz zz), axes[3*(j-1)..].
void* hk_new(int njoints, const int* types, const int* parents, const double* placements,
             const double* axes, const double* inertias, const double* armature,
             const double* gravity, int foot_parent, const double* foot_placement) {
  try {
    auto* k = new Kernel();
    Model& m = k->model;
    m.gravity.linear(Eigen::Vector3d(gravity[0], gravity[1], gravity[2]));
    for (int j = 0; j < njoints; ++j) {
      const double* P = placements + 12 * j;
      Eigen::Matrix3d R;
      R << P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8];
      pin::SE3 M(R, Eigen::Vector3d(P[9], P[10], P[11]));
      Eigen::Vector3d ax(axes[3 * j], axes[3 * j + 1], axes[3 * j + 2]);
      std::string name = "j" + std::to_string(j + 1);
      pin::JointIndex id;
      switch (types[j]) {
        case 1: id = m.addJoint(parents[j], Joints::JointModelRX(), M, name); break;
        case 2: id = m.addJoint(parents[j], Joints::JointModelRY(), M, name); break;
        case 3: id = m.addJoint(parents[j], Joints::JointModelRZ(), M, name); break;
        case 4: id = m.addJoint(parents[j], Joints::JointModelPX(), M, name); break;
        case 5: id = m.addJoint(parents[j], Joints::JointModelPY(), M, name); break;
        case 6: id = m.addJoint(parents[j], Joints::JointModelPZ(), M, name); break;
        case 7: id = m.addJoint(parents[j], Joints::JointModelRevoluteUnaligned(ax), M, name); break;
        case 8: id = m.addJoint(parents[j], Joints::JointModelPrismaticUnaligned(ax), M, name); break;
        default: g_error = "joint " + std::to_string(j + 1) + ": unsupported joint type code "
                           + std::to_string(types[j]); delete k; return nullptr;
      }
      const double* I = inertias + 10 * j;
      pin::Symmetric3 S(I[4], I[5], I[6], I[7], I[8], I[9]);
      m.inertias[id] = pin::Inertia(I[0], Eigen::Vector3d(I[1], I[2], I[3]), S);
    }
    for (int i = 0; i < m.nv; ++i) m.armature[i] = armature[i];
    if (foot_parent >= 0) {
      const double* P = foot_placement;
      Eigen::Matrix3d R;
      R << P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8];
      k->foot = (int)m.addFrame(pin::Frame("foot", foot_parent, 0,
                                           pin::SE3(R, Eigen::Vector3d(P[9], P[10], P[11])),
                                           pin::OP_FRAME));
    }
    k->data = Data(m);
    k->J = Data::Matrix6x::Zero(6, m.nv);
    k->tau = Eigen::VectorXd::Zero(m.nv);
    return k;
  } catch (const std::exception& e) {
    g_error = e.what();
    return nullptr;
  }
}

void hk_free(void* h) { delete static_cast<Kernel*>(h); }
int hk_nq(void* h) { return static_cast<Kernel*>(h)->model.nq; }
int hk_nv(void* h) { return static_cast<Kernel*>(h)->model.nv; }

void hk_set_contact(void* h, double k_ground, double c_ground, double mu, double b_ground,
                    int vector_space, int hunt_crossley, double exponent, double alpha) {
  auto* k = static_cast<Kernel*>(h);
  k->k_ground = k_ground; k->c_ground = c_ground; k->mu = mu; k->b_ground = b_ground;
  k->vector_space = vector_space != 0;
  k->hunt_crossley = hunt_crossley; k->exponent = exponent; k->alpha = alpha;
}

// rows: index, lo, hi, k, c
void hk_set_stops(void* h, int n, const double* rows) {
  auto* k = static_cast<Kernel*>(h);
  k->stops.clear();
  for (int i = 0; i < n; ++i) {
    const double* r = rows + 5 * i;
    k->stops.push_back(Stop{(int)r[0], r[1], r[2], r[3], r[4]});
  }
}

void hk_bind(void* h, double* q, double* v, double* motors, int n_motors, double* out) {
  auto* k = static_cast<Kernel*>(h);
  k->q = q; k->v = v; k->motors = motors; k->n_motors = n_motors; k->out = out;
}

// One substep's rigid-body part (plant.py's docstring): stops, ground, aba, Euler.
static void plant_step(Kernel& k, double dt) {
  Model& m = k.model;
  Data& d = k.data;
  const int nv = m.nv;
  Eigen::Map<Eigen::VectorXd> q(k.q, m.nq), v(k.v, nv);
  Eigen::VectorXd& tau = k.tau;
  for (const Stop& s : k.stops) {
    const double x = q[s.index];
    if (x < s.lo) {
      const double f = s.k * (s.lo - x) - s.c * v[s.index];
      if (f > 0.0) tau[s.index] += f;      // one-sided: never pulls
    } else if (x > s.hi) {
      const double f = s.k * (x - s.hi) + s.c * v[s.index];
      if (f > 0.0) tau[s.index] -= f;
    }
  }
  if (k.foot >= 0) {
    k.J.setZero();
    pin::computeFrameJacobian(m, d, q, k.foot, pin::LOCAL_WORLD_ALIGNED, k.J);
    const double pz = pin::updateFramePlacement(m, d, k.foot).translation()[2];
    if (pz < 0.0) {
      double vx = 0.0, vz = 0.0;
      for (int i = 0; i < nv; ++i) { vx += k.J(0, i) * v[i]; vz += k.J(2, i) * v[i]; }
      const double d = -pz;                                        // penetration
      double fz = k.hunt_crossley                                  // normal force
          ? k.k_ground * (k.exponent == 1.0 ? d : std::pow(d, k.exponent)) * (1.0 - k.alpha * vz)
          : k.k_ground * d - k.c_ground * vz;
      double fx = 0.0;
      if (fz > 0.0) {
        const double cap = k.mu * fz;                              // viscous, capped by Coulomb
        fx = -k.b_ground * vx;
        fx = fx > cap ? cap : fx < -cap ? -cap : fx;
        for (int i = 0; i < nv; ++i) tau[i] += fx * k.J(0, i) + fz * k.J(2, i);
      } else {
        fz = 0.0;
      }
      k.out[0] = fx; k.out[1] = fz; k.out[2] = 1.0;
      if (fz > k.out[3]) k.out[3] = fz;
    } else {
      k.out[0] = k.out[1] = k.out[2] = 0.0;
    }
  }
  // LOCAL: the same forward dynamics as pinocchio.aba's default, a few % cheaper on a chain
  const Eigen::VectorXd& a = pin::aba(m, d, q, v, tau, pin::Convention::LOCAL);
  if (k.vector_space) {
    for (int i = 0; i < nv; ++i) { v[i] += a[i] * dt; q[i] += v[i] * dt; }
  } else {
    v += a * dt;
    Eigen::VectorXd qn = pin::integrate(m, q, v * dt);
    q = qn;
  }
}

// One substep's motor part, per motor (motor.py's docstring): encoder and velocity estimate,
// firmware law, torque limit, current lag, supply voltage and back-EMF, friction. Adds the joint
// torque to k.tau.
static void motor_step(Kernel& k, double dt) {
  for (int n = 0; n < k.n_motors; ++n) {
    double* r = k.motors + (size_t)n * N_MOTOR_FIELDS;
    const int vi = (int)r[F_v_index];
    const double q = k.q[vi], qdot = k.v[vi];
    r[F_q] = q; r[F_qdot] = qdot;
    const double w = qdot * r[F_v_per_qdot];                  // true speed, motor side
    // the drive's velocity: encoder differences (raw counts: a set-zero is no motion), low-passed
    const double p_raw = std::floor((q * r[F_p_per_q] + r[F_p_at_q0]) * r[F_inv_step] + 0.5) * r[F_p_step];
    if (r[F_vf_beta] > 0.0) {
      r[F_v_est] += r[F_vf_beta] * ((p_raw - r[F_p_raw_prev]) / dt - r[F_v_est]);
    } else {
      r[F_v_est] = w;
    }
    r[F_p_raw_prev] = p_raw;
    double p, vel;
    if (r[F_stuck] != 0.0) {
      p = r[F_stuck_p]; vel = r[F_stuck_v];
    } else {
      p = std::floor((q * r[F_p_per_q] + r[F_p_at_q0] - r[F_p_zero]) * r[F_inv_step] + 0.5)
          * r[F_p_step];
      vel = r[F_v_est];
    }
    const int mode = (int)r[F_mode];
    const double tp = r[F_t_peak];
    double t_em;
    if (mode == 0) {
      t_em = r[F_t_req] = 0.0;          // bridge off: no torque at once
    } else {
      double t;
      if (mode == 1) {                  // MIT driver law
        t = r[F_kp] * (r[F_p_des] - p) + r[F_kd] * (r[F_v_des] - vel) + r[F_t_ff];
      } else if (mode == 2) {           // ODrive TORQUE_CONTROL
        t = r[F_t_ff];
      } else {                          // ODrive cascade: (position ->) velocity -> torque
        constexpr double two_pi = 6.283185307179586;
        const double vel_sp = mode == 3
            ? r[F_pos_gain] * (r[F_input_pos_rev] - p / two_pi) + r[F_vel_ff_rev_s]
            : r[F_input_vel_rev_s];
        const double err = vel_sp - vel / two_pi;
        t = r[F_vel_gain] * err + r[F_vel_integrator] + r[F_torque_ff_Nm];
        if (-tp < t && t < tp) r[F_vel_integrator] += r[F_vel_int_gain] * dt * err;  // anti-windup
      }
      t = t > tp ? tp : t < -tp ? -tp : t;
      r[F_t_req] = t;
      t_em = r[F_t_em] + r[F_alpha] * (t - r[F_t_em]);   // first-order current loop
    }
    if (r[F_v_supply] > 0.0) {
      // the winding's voltage R I + k_e w cannot exceed the supply: the torque-speed curve. Past
      // the speed where the back-EMF alone exceeds it, current flows whatever the drive wants
      // (through the bridge's diodes even when it is off) and brakes the motor.
      const double emf = r[F_ke] * w, V = r[F_v_supply], R = r[F_r_ohm];
      const double i_lo = (-V - emf) / R, i_hi = (V - emf) / R;
      const double i = t_em * r[F_inv_kt];
      if (i < i_lo) t_em = i_lo / r[F_inv_kt];
      else if (i > i_hi) t_em = i_hi / r[F_inv_kt];
    }
    r[F_t_em] = t_em;
    const double a = std::fabs(t_em);
    if (a > r[F_t_abs_max]) r[F_t_abs_max] = a;
    r[F_i2_sum] += t_em * t_em;
    r[F_steps] += 1.0;
    const double x = qdot * r[F_inv_veps];
    const double fric = r[F_fc] * (x > 1.0 ? 1.0 : x < -1.0 ? -1.0 : x) + r[F_b] * qdot;
    const double tau_em = t_em * r[F_kt_scale] * r[F_tau_per_t];   // the true torque constant
    r[F_tau_em_joint] = tau_em;
    r[F_tau] = tau_em - fric;
    if (std::fabs(r[F_tau]) > std::fabs(r[F_tau_peak])) r[F_tau_peak] = r[F_tau];
    k.tau[vi] += r[F_tau];
  }
}

// A state that is not finite any more (a diverged integration, a NaN torque) stops the run
// with a message naming the coordinate, instead of NaN replies on the bus.
static bool finite_state(const Kernel& k, int substep) {
  for (int i = 0; i < k.model.nq; ++i) {
    if (!std::isfinite(k.q[i]) || (i < k.model.nv && !std::isfinite(k.v[i]))) {
      g_error = "the emulated state is not finite after substep " + std::to_string(substep + 1)
                + ": q[" + std::to_string(i) + "] = " + std::to_string(k.q[i]) + ", v["
                + std::to_string(i) + "] = " + std::to_string(k.v[i]);
      return false;
    }
  }
  return true;
}

// n substeps with the bound motors driving the joints. 0, or -1 with hk_last_error().
int hk_run(void* h, int n, double dt) {
  auto* k = static_cast<Kernel*>(h);
  try {
    if (k->out) k->out[3] = 0.0;              // the period's peaks, from every substep
    for (int m = 0; m < k->n_motors; ++m) k->motors[(size_t)m * N_MOTOR_FIELDS + F_tau_peak] = 0.0;
    for (int s = 0; s < n; ++s) {
      k->tau.setZero();
      motor_step(*k, dt);
      plant_step(*k, dt);
      if (!finite_state(*k, s)) return -1;
    }
    for (int m = 0; m < k->n_motors; ++m) {   // the devices see the state at the period's end
      double* r = k->motors + (size_t)m * N_MOTOR_FIELDS;
      const int vi = (int)r[F_v_index];
      r[F_q] = k->q[vi]; r[F_qdot] = k->v[vi];
    }
    return 0;
  } catch (const std::exception& e) {
    g_error = e.what();
    return -1;
  }
}

// One substep with given generalized torques (no motors): the plant's own tests.
int hk_step_torque(void* h, const double* tau, double dt) {
  auto* k = static_cast<Kernel*>(h);
  try {
    for (int i = 0; i < k->model.nv; ++i) k->tau[i] = tau[i];
    plant_step(*k, dt);
    return finite_state(*k, 0) ? 0 : -1;
  } catch (const std::exception& e) {
    g_error = e.what();
    return -1;
  }
}

// Forward dynamics only (the build's self-check against pinocchio.aba).
int hk_aba(void* h, const double* q, const double* v, const double* tau, double* a_out) {
  auto* k = static_cast<Kernel*>(h);
  try {
    const int nq = k->model.nq, nv = k->model.nv;
    Eigen::Map<const Eigen::VectorXd> Q(q, nq), V(v, nv), T(tau, nv);
    const Eigen::VectorXd& a = pin::aba(k->model, k->data, Q, V, T);
    for (int i = 0; i < nv; ++i) a_out[i] = a[i];
    return 0;
  } catch (const std::exception& e) {
    g_error = e.what();
    return -1;
  }
}

}  // extern "C"
