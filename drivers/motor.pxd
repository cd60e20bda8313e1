# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

# JointMap: its __slots__ as members (no __dict__: no other attribute, as in the .py)
cdef class JointMap:
    cdef public object spec, dn, inv_dn, offset, k_gain
