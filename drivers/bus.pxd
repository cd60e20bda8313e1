# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

cimport cython


# _Motor and _Bus: their __slots__ as members (no __dict__: no other attribute, as in the .py)
cdef class _Motor:
    cdef public object index, spec, joint, adapter, jmap, limits, stats, mode, reading, t_reply
    cdef public object awaiting, fresh, grace, out, last_frames, kd_damp, bus, ack, stop, next_send
    cdef public object sends_left


cdef class _Bus:
    cdef public object channel, bus, io, motors, routes, stats, error, bus_off, rx_dead


cdef class MotorBus:
    cdef dict __dict__
    cdef object __weakref__
    cdef public object _closed, safety, reply_timeout_s, interface, handle_signals, _signals_cm, _motors
    cdef public object _by_joint, _buses, faults, close_errors, _engaged, _stopping, _stop_report, last_states
    cdef public object _deadline, _rounds_out, _rounds_in

    # the control cycle's methods: C calls between them, their motors and buses typed (a
    # member read on m or b is then a load)
    cpdef collect(self)
    @cython.locals(m=_Motor)
    cpdef send(self, commands, timeout_s=*)
    @cython.locals(b=_Bus, m=_Motor)
    cpdef _send_phase(self, timeout_s)
    @cython.locals(b=_Bus, m=_Motor)
    cpdef _collect_phase(self, required, check)
    cpdef _drain(self, _Bus b)
    @cython.locals(m=_Motor)
    cpdef _dispatch(self, _Bus b, msg)
    @cython.locals(m=_Motor, b=_Bus)
    cpdef _finish(self, required, check)
