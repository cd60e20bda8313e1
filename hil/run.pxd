# Cython reads this beside the .py when a wheel compiles the control tick (CMakeLists.txt,
# HIL_COMPILE_TICK): the classes below become extension types whose attributes are C struct
# members, so a method's self.x is a load, not a dict lookup (docs/design.md, "Speed"). The .py
# stays the source; __dict__ keeps any other attribute working. Without Cython it is not read.

cdef class LinkMonitor:
    cdef dict __dict__
    cdef public object joints, stale_cycles, window, max_fraction, limit, stale, _ring, _i, in_window
    cdef public object peak_in_window, lost, cycles


cdef class ReplyCounter:
    cdef dict __dict__
    cdef public object _stats, _seen

