"""drivers: wire protocols and bus I/O for the motor drivers (host side), and the
codecs the emulator shares (server side).  Depends on no other package of ours.

Modules (each documents its final API in its docstring):

    drivers.errors               DriverError tree: FrameError, EncodeError, ProtocolNotFound,
                                 SafetyFault (SoftLimitFault, OverspeedFault, LimitFault,
                                 WatchdogFault, MotorErrorFault, BusFault)
    drivers.protocols            get_protocol(name) registry ("mit", "odrive"; plugins via the
                                 "hil.protocols" entry-point group), register_protocol
    drivers.protocols.base       Frame, MotorReading, Protocol (the adapter ABC)
    drivers.protocols.mit        MIT Mini Cheetah codec (pure) + MitProtocol adapter
    drivers.protocols.odrive     ODrive CANSimple codec (pure) + ODriveProtocol adapter
    drivers.motor                JointLimits, MotorSpec, JointCommand, JointState, JointMap:
                                 the one place joint <-> motor conversion happens
    drivers.safety               SafetyConfig, clamp_command, shutdown_signals, Terminated
    drivers.bus                  MotorBus (python-can, one bus per channel), MotorStats,
                                 BusStats, StopReport / JointStop (what the safe stop reached),
                                 add_bus_arguments, channel_map

The codecs and ``drivers.motor`` import nothing from python-can; only ``drivers.bus``
does.  Importing this package imports nothing else.
"""
