# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

cdef class LinkMonitor:
    cdef dict __dict__
    cdef public object joints, stale_cycles, window, max_fraction, limit, stale, _ring, _i, in_window
    cdef public object peak_in_window, lost, cycles


cdef class ReplyCounter:
    cdef dict __dict__
    cdef public object _stats, _seen
