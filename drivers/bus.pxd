# Cython reads this beside the .py when a wheel compiles the control tick (CMakeLists.txt,
# HIL_COMPILE_TICK): the classes below become extension types whose attributes are C struct
# members, so a method's self.x is a load, not a dict lookup (docs/design.md, "Speed"). The .py
# stays the source; __dict__ keeps any other attribute working. Without Cython it is not read.

cdef class MotorBus:
    cdef dict __dict__
    cdef object __weakref__
    cdef public object _closed, safety, reply_timeout_s, interface, handle_signals, _signals_cm, _motors
    cdef public object _by_joint, _buses, faults, close_errors, _engaged, _stopping, _stop_report, last_states
    cdef public object _deadline, _rounds_out, _rounds_in

