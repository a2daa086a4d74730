"""GroundVibration: ground (bottom-plate) motion source as a co-simulation FMU (thin FMI shell)."""

import importlib
import os

# the FMU's own copy of the core (this file is <module>_core/shell.py there), or cosim
_pkg = importlib.import_module(__package__ if (__package__ or "").endswith("_core") else "cosim")
_slave, _iface = _pkg.fmu.slave, _pkg.fmu.interfaces
_ground, _err, _stream = _pkg.core.ground, _pkg.core.errors, _pkg.core.ground_feed


class GroundVibration(_slave.ArraySlave):
    """Ground pose and rate; the rate is the exact derivative of the pose signal.

    mode: steps (Fig. 4 schedule, raised-cosine rise), sine, chirp, vc
    (floor vibration to a vibration-criterion class), table (CSV file).
    """

    description = ("Ground-vibration source for the 6-DoF isolation table: steps, sine, "
                   "chirp, VC-class floor vibration or a recorded table")

    outputs_before_step = False
    native_regions = _ground.GroundSignal.PROGRAM_REGIONS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = _iface.declare_source(self)
        self.finalize()
        self.native_values = {"y": self.v.y}
        self.signal = None
        self._feed = None            # the stream's feed, made for the experiment's start

    def experiment(self, start_time):
        self._feed = _stream.StreamFeed(start_time)

    def check_other(self, name, value):
        if name == "seed" and not (isinstance(value, int) and value >= 0):
            return f"seed = {value!r} is out of range; expected a non-negative integer"
        if name == "mode" and value not in _ground.MODES:
            return f"mode = {value!r} is unknown; expected one of {list(_ground.MODES)}"
        if name == "vc_class" and value not in _ground.VC_CLASSES:
            return (f"vc_class = {value!r} is unknown; expected one of "
                    f"{list(_ground.VC_CLASSES)}")
        return None

    def apply_parameters(self):
        r, p = self.real, self.v.params
        # an FMU state restore applies the parameters again: keep a signal built from the
        # same ones (a long table is not parsed again)
        key = (self.mode, self.vc_class, self.seed, self.table_file,
               b"".join(r[i].tobytes() for i in p.values()))
        if key == getattr(self, "_signal_key", None):
            return None
        try:
            self.signal = _ground.make_ground_signal(
                self.mode, vc_class=self.vc_class, seed=self.seed,
                table_file=self._table_path(), **{k: r[i] for k, i in p.items()})
        except _err.ParameterError as exc:
            return f"parameters rejected ({self.mode} mode): {exc}"
        self._signal_key = key
        return None

    def _table_path(self) -> str:
        # a relative path names a file in the FMU's resources (an SSP export's copy carries
        # its table there), else the importer's working folder
        path = self.table_file
        if path and not os.path.isabs(path) and self.resources is not None:
            inside = os.path.join(str(self.resources), path)
            if os.path.exists(inside):
                return inside
        return path

    def update_outputs(self):
        q, dq = self.signal(self._time)
        y = self.v.y
        self.real[y.start:y.start + 6] = q
        self.real[y.start + 6:y.stop] = dq

    def step(self, t, h):
        return None                  # the time is all the state there is

    def native_program(self, h):
        # the outputs at the coming points: looked up in the signal's own table (ideal
        # steps), or read from a stream of the points a master on the grid reaches
        if self.signal.tabulated() is not None:
            return self.signal.program(h)
        if self._feed is None:
            self._feed = _stream.StreamFeed(0.0)
        return self._feed.program(self.signal, self._time, h)
