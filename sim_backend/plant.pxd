# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

cdef class Plant:
    cdef dict __dict__
    cdef public object cfg, leg, dt_s, t_s, n_joints, _free, _free_data, has_body, has_foot, held, ground
    cdef public object _stops_free, _stops_locked, _x, _xdot, _out, fields, motor_table, _kernels, z0_m
    cdef public object _locked, _locked_data, _jslice, _tau, _foot, _kernel, _q, _v, _jidx, _model, _data
    cdef public object _stops

    cpdef state(self)
    cpdef foot_forces(self)
    cpdef run(self, n, dt_s)
