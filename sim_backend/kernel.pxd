# Cython reads this beside the .py when a wheel compiles the control tick (CMakeLists.txt,
# HIL_COMPILE_TICK): the classes below become extension types whose attributes are C struct
# members, so a method's self.x is a load, not a dict lookup (docs/design.md, "Speed"). The .py
# stays the source; __dict__ keeps any other attribute working. Without Cython it is not read.

cdef class Kernel:
    cdef dict __dict__
    cdef public object model, nv, _k, _bufs, _run

