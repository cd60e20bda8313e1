# Cython reads this beside the .py when a wheel compiles the control tick (CMakeLists.txt,
# HIL_COMPILE_TICK): the classes below become extension types whose attributes are C struct
# members, so a method's self.x is a load, not a dict lookup (docs/design.md, "Speed"). The .py
# stays the source; __dict__ keeps any other attribute working. Without Cython it is not read.

cdef class Emulator:
    cdef dict __dict__
    cdef public object cfg, em, lockstep, plant, period_s, substeps, dt_s, specs, devices, channels, _route
    cdef public object fd_channels, faults, _faulty, truth, _release_N, _table, _truth_motors, t_s, stats
    cdef public object finished, _queue, _seq, _latency, _late, _heard, _seen_ids, wires, _data_bitrate, timed

