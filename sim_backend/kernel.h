// The physics kernel's interface (kernel.cpp), as _kernel_bindings.cpp calls it: an opaque
// handle per Pinocchio model, numpy buffers bound by pointer, 0 / -1 and hk_last_error().
// Neither side includes the other's headers: kernel.cpp no Python, the binding no Pinocchio.
#pragma once

extern "C" {

const char* hk_motor_fields();      // the motor table's column names, "a,b,...,"
const char* hk_last_error();        // this thread's last error message

// A model from kernel.py's joint table (see kernel.cpp); nullptr with hk_last_error().
void* hk_new(int njoints, const int* types, const int* parents, const double* placements,
             const double* axes, const double* inertias, const double* armature,
             const double* gravity, int foot_parent, const double* foot_placement);
void hk_free(void* h);
int hk_nq(void* h);
int hk_nv(void* h);
void hk_set_contact(void* h, double k_ground, double c_ground, double mu, double b_ground,
                    int vector_space, int hunt_crossley, double exponent, double alpha);
void hk_set_stops(void* h, int n, const double* rows);     // rows: index, lo, hi, k, c
void hk_bind(void* h, double* q, double* v, double* motors, int n_motors, double* out);
int hk_run(void* h, int n, double dt);
int hk_step_torque(void* h, const double* tau, double dt);
int hk_aba(void* h, const double* q, const double* v, const double* tau, double* a_out);

}  // extern "C"
