"""Shared by ``fluxprobe acquire`` and ``fluxprobe scan``: config, devices, the simulated lab.

Config file (JSON or YAML, every section optional)::

    {
      "tdc":   {"kind": "simulated" | "usb" | "phlib", ...},   # drivers.connect configs
      "galvo": {"kind": "simulated" | "serial", ...},
      "tdc_settings": {"sync_divider": 1, "cfd_level_mV": [100, 100], ...},
      "faults": {"usb_disconnect_after_records": 100000,     # simulated devices only
                 "galvo_silent_after_moves": 10}
    }

Without a config both devices are simulated and the TDC's photons come from the simulated
lab (``--scene``, default the fan of E.3.1).  Heavy imports happen inside the functions.
"""

from __future__ import annotations

import math

_SECTIONS = {"tdc", "galvo", "tdc_settings", "faults"}
_FAULTS = {"usb_disconnect_after_records", "galvo_silent_after_moves"}


def quiet_library_logs() -> None:
    """Keep driver warnings (retries, overruns) off the terminal: the command reports
    faults itself in one line.  Logging stays untouched when the application configured
    it (root handlers exist) or ``FLUXPROBE_DEBUG=1``."""
    import logging
    import os

    root = logging.getLogger()
    if not root.handlers and os.environ.get("FLUXPROBE_DEBUG") != "1":
        root.addHandler(logging.NullHandler())


def load_config(path: str | None) -> dict:
    """Read and check the top level of a config file (sections validated by drivers)."""
    from fluxprobe.errors import InputError

    if path is None:
        return {}
    from fluxprobe.probing.mapping_file import read_mapping

    data = read_mapping(path, what="config", empty_ok=True)
    if not data:
        return {}
    if not isinstance(data, dict):
        raise InputError(f"config {path!r} must be a mapping with sections {sorted(_SECTIONS)}")
    bad = sorted(set(data) - _SECTIONS)
    if bad:
        raise InputError(f"config {path!r}: unknown section(s) {bad}; known: {sorted(_SECTIONS)}")
    faults = data.get("faults") or {}
    if not isinstance(faults, dict) or set(faults) - _FAULTS:
        raise InputError(f"config {path!r}: 'faults' takes only {sorted(_FAULTS)}")
    for k, v in faults.items():
        if not isinstance(v, int) or v < 0:
            raise InputError(f"config {path!r}: faults.{k} must be an integer >= 0")
    return data


def parse_pair(text: str, what: str) -> tuple[float, float]:
    """``"A,B"`` → two finite floats (argparse-friendly errors via InputError)."""
    from fluxprobe.errors import InputError

    parts = text.split(",")
    try:
        a, b = (float(v) for v in parts)
    except ValueError:
        raise InputError(f"{what} must be two numbers 'A,B', got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{what} must be finite, got {text!r}")
    return a, b


class Devices:
    """The TDC (and optionally the galvo) a command uses, with the lab source if simulated."""

    def __init__(
        self,
        config: dict,
        *,
        scene: str | None,
        fast: bool,
        need_galvo: bool,
        start_phase: str = "random",
    ) -> None:
        from fluxprobe.drivers import connect_galvo, connect_tdc
        from fluxprobe.errors import InputError

        self.config = config
        tdc_cfg = dict(config.get("tdc") or {})
        galvo_cfg = dict(config.get("galvo") or {})
        faults = dict(config.get("faults") or {})
        self.simulated_tdc = tdc_cfg.get("kind", "simulated") == "simulated"
        self.simulated_galvo = galvo_cfg.get("kind", "simulated") == "simulated"
        self.source = None
        self.lab = None
        self.tdc = None
        self.galvo = None
        if self.simulated_tdc:
            from fluxprobe.drivers.sim_lab import LabPhotonSource
            from fluxprobe.probing.simulate.lab import lab_scene

            self.lab = lab_scene(scene or tdc_cfg.pop("lab_scene", None) or "fan")
            tdc_cfg.pop("lab_scene", None)
            self.source = LabPhotonSource(self.lab, start_phase=start_phase)
            if fast:
                tdc_cfg["paced"] = False
        elif scene is not None:
            raise InputError(
                "--scene applies to the simulated lab only (the config names a "
                f"{tdc_cfg.get('kind')!r} TDC)"
            )
        elif fast:
            raise InputError("--fast applies to the simulated TDC only")
        if faults and not (self.simulated_tdc and self.simulated_galvo):
            raise InputError("config 'faults' apply to simulated devices only")
        self.galvo_silent_after = faults.get("galvo_silent_after_moves")
        self.moves = 0
        try:
            self.tdc = connect_tdc(tdc_cfg, source=self.source)
            n = faults.get("usb_disconnect_after_records")
            if n is not None:
                self.tdc.device.disconnect_after_records = n
            self.settings = self.tdc.configure(config.get("tdc_settings"))
            if need_galvo:
                listener = (
                    self.source.set_position
                    if self.simulated_galvo and self.source is not None
                    else None
                )
                self.galvo = connect_galvo(galvo_cfg, listener=listener)
        except BaseException:
            self.close()
            raise

    @property
    def dead_time_s(self) -> float | None:
        return self.lab.detector.dead_time_s if self.lab is not None else None

    def device_metadata(self) -> dict:
        tdc = self.tdc
        out = {
            "tdc": {
                "kind": "simulated"
                if self.simulated_tdc
                else (self.config.get("tdc") or {}).get("kind"),
                "class": type(tdc).__name__,
                "resolution_s": tdc.resolution_s,
                "settings": self.settings.model_dump(mode="json"),
            }
        }
        if self.galvo is not None:
            out["galvo"] = {
                "kind": "simulated" if self.simulated_galvo else "serial",
                "identity": self.galvo.identify(),
            }
        return out

    def scene_metadata(self) -> dict | None:
        if self.lab is None:
            return None
        from fluxprobe.probing.simulate.lab import UniformLab

        md = {"lab": self.lab.name, "seed": self.lab.seed, "start_phase": self.source.start_phase}
        if isinstance(self.lab, UniformLab):
            md["scene"] = self.lab.scene.model_dump(mode="json")
        return md

    def move(self, x: float, y: float, settle_s: float, timeout_s: float = 2.0) -> None:
        """Move the galvos, wait until settled (+ ``settle_s``), check the lab follows."""
        import time

        from fluxprobe.errors import DeviceError

        if self.galvo_silent_after is not None and self.moves >= self.galvo_silent_after:
            self.galvo.controller.silent = True
        self.galvo.move_and_settle(x, y, timeout_s=timeout_s)
        self.moves += 1
        if settle_s > 0:
            time.sleep(settle_s)
        if self.source is not None and self.simulated_galvo:
            px, py = self.source.position  # the protocol carries 1e-4 deg
            if abs(px - x) > 6e-5 or abs(py - y) > 6e-5:
                raise DeviceError(f"simulated lab did not follow the galvo to ({x:g}, {y:g}) deg")

    def close(self) -> None:
        for dev in (self.galvo, self.tdc):
            if dev is not None:
                try:
                    dev.close()
                except Exception:  # closing after a fault must not mask the fault
                    pass


def fault_kind(exc: BaseException) -> str:
    from fluxprobe.errors import DeviceDisconnected, DeviceTimeout

    if isinstance(exc, DeviceDisconnected):
        return "usb_disconnect"
    if isinstance(exc, DeviceTimeout):
        return "device_timeout"
    return "device_error"
