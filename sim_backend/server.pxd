# Cython's declarations for this module in a wheel's compiled tick (CMakeLists.txt HIL_COMPILE_TICK;
# why and the rules: docs/design.md, "Speed"). The .py is the source; tests/wheel/test_tick_pxd.py
# holds the two in step. Without Cython it is not read.

cimport cython

from sim_backend.motor cimport Device
from sim_backend.plant cimport Plant


cdef class Emulator:
    cdef dict __dict__
    cdef public object cfg, em, lockstep, plant, period_s, substeps, dt_s, specs, devices, channels, _route
    cdef public object fd_channels, faults, _faulty, truth, _release_N, _table, _truth_motors, t_s, stats
    cdef public object finished, _queue, _seq, _latency, _late, _heard, _seen_ids, wires, _data_bitrate, timed

    # a frame in, a period on: C calls, the device typed (its cpdef methods: sim_backend/motor.pxd)
    @cython.locals(dev=Device)
    cpdef handle(self, arbitration_id, data, channel=*, is_remote=*, t_now_s=*)
    cpdef _emit(self, list out, Device dev, frame, t_now, reply)
    cpdef due(self, t_s=*)
    @cython.locals(d=Device, plant=Plant)
    cpdef advance(self)
    @cython.locals(p=Plant)
    cpdef truth_row(self)
