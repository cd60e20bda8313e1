# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

cdef class Emulator:
    cdef dict __dict__
    cdef public object cfg, em, lockstep, plant, period_s, substeps, dt_s, specs, devices, channels, _route
    cdef public object fd_channels, faults, _faulty, truth, _release_N, _table, _truth_motors, t_s, stats
    cdef public object finished, _queue, _seq, _latency, _late, _heard, _seen_ids, wires, _data_bitrate, timed
