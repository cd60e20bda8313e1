# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

# The per-frame and per-period methods are cpdef: C calls between them (a Python subclass,
# ODriveDevice's, still overrides them). No __dict__: an instance with one costs each cpdef call
# Cython's check for a Python override (an attribute lookup, its cache thrashed by two devices);
# a Python subclass has its own dict, and that check, as it must.

cdef class Device:
    cdef public object drive, _f, _r, _row
    cdef public object _i_q, _i_qdot, _i_t_em, _i_i2, _i_tmax, _i_steps, _i_stuck, _i_v_est, _i_p_zero, _i_mode
    cdef public object spec, joint, channel, index
    cdef public object _p_per_q, _p_at_q0, _v_per_qdot, _tau_per_t, kt_out_Nm_per_A, _kt2, p_step_rad, _inv_step
    cdef public object _t_oc, _ambient_C, _r_th, _tau_th, _r_w, _t_max_C, _noise_m, _bias_m, _rng, _noise
    cdef public object timeout_s, temperature_C, forced_error, last_frame_t_s, frames, malformed

    cpdef encoder(self)
    cpdef measured_torque(self)
    cpdef sync_mode(self)
    cpdef tick(self, t_s, dt_s)
    cpdef code(self, name)
    cpdef set_error(self, code)
    cpdef receive(self, arbitration_id, data, is_remote, t_s)


cdef class MitDevice(Device):
    cdef public object ranges, dlc, layout, _damiao, motor_id, master_id, motor_mode, error, timed_out, _i_cmd

    cpdef code(self, name)
    cpdef set_error(self, code)
    cpdef sync_mode(self)
    cpdef tick(self, t_s, dt_s)
    cpdef receive(self, arbitration_id, data, is_remote, t_s)
    cpdef _heard(self, t_s)
    cpdef store(self, p_des, v_des, kp, kd, t_ff)
    cpdef reading(self)
    cpdef reply(self)
