# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

cdef class Device:
    cdef dict __dict__
    cdef public object drive, _f, _r, _row
    cdef public object _i_q, _i_qdot, _i_t_em, _i_i2, _i_tmax, _i_steps, _i_stuck, _i_v_est, _i_p_zero, _i_mode
    cdef public object spec, joint, channel, index
    cdef public object _p_per_q, _p_at_q0, _v_per_qdot, _tau_per_t, kt_out_Nm_per_A, _kt2, p_step_rad, _inv_step
    cdef public object _t_oc, _ambient_C, _r_th, _tau_th, _r_w, _t_max_C, _noise_m, _bias_m, _rng, _noise
    cdef public object timeout_s, temperature_C, forced_error, last_frame_t_s, frames, malformed


cdef class MitDevice(Device):
    cdef public object ranges, dlc, layout, _damiao, motor_id, master_id, motor_mode, error, timed_out, _i_cmd
