# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

cdef class TorqueKalman:
    cdef dict __dict__
    cdef public object n, implementation, a, q, r, x, P, _kf
