"""Start and stop the bundled ArduCopter SITL (../shared/ardupilot-sitl/README.txt).

The bundle is found through UAVJAM_ARDUPILOT_SITL (a folder), else ../shared/ardupilot-sitl
beside the repository. A missing binary is a SitlNotFound error that says how to point at
one. SITL exits when the process that started it exits, and it boots only once a client
connects on its TCP port (5760 + 10 * instance).
"""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import FlightOptionsError, SitlError, SitlNotFound
from .geo import CMAC, Home

ENV_VAR = "UAVJAM_ARDUPILOT_SITL"
REPO_ROOT = Path(__file__).resolve().parents[2]


def bundle_dir() -> Path:
    """The folder holding arducopter and default_params/copter.parm (checked)."""
    d = Path(os.environ.get(ENV_VAR) or REPO_ROOT.parent / "shared" / "ardupilot-sitl")
    binary, parm = d / "arducopter", d / "default_params" / "copter.parm"
    if not binary.is_file() or not os.access(binary, os.X_OK):
        raise SitlNotFound(f"ArduCopter SITL: no executable {binary}; set {ENV_VAR} to the folder "
                           "of the ArduCopter SITL bundle (arducopter, "
                           "default_params/copter.parm)")
    if not parm.is_file():
        raise SitlNotFound(f"ArduCopter SITL: no {parm}; set {ENV_VAR} to a complete bundle")
    return d


@dataclass
class Sitl:
    """One running arducopter; `stop()` ends it by PID."""

    instance: int = 1
    speedup: float = 10.0
    home: Home = CMAC
    heading_deg: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    workdir: Path | None = None
    proc: subprocess.Popen | None = None
    #: The heartbeat's system id (SYSID_THISMAV; a fleet needs one per vehicle); None: 1.
    sysid: int | None = None

    @property
    def port(self) -> int:
        return 5760 + 10 * self.instance

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    @property
    def extra_urls(self) -> list[str]:
        """SERIAL1 and SERIAL2: further MAVLink ports (a second observer)."""
        return [f"tcp:127.0.0.1:{self.port + 2}", f"tcp:127.0.0.1:{self.port + 3}"]

    def start(self, wait_listen_s: float = 10.0) -> "Sitl":
        d = bundle_dir()
        if self.workdir is None:
            self.workdir = Path(tempfile.mkdtemp(prefix=f"uavjam-sitl-I{self.instance}-"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ)
        shim = d / "tools" / "loopback_bind.so"
        if shim.is_file():
            old = env.get("LD_PRELOAD")
            env["LD_PRELOAD"] = str(shim) + (":" + old if old else "")
        h = self.home
        cmd = [str(d / "arducopter"), "--model", "+", "--speedup", f"{self.speedup:g}",
               "--defaults", str(d / "default_params" / "copter.parm"),
               "--home", f"{h.lat_deg},{h.lon_deg},{h.alt_m},{self.heading_deg:g}",
               f"-I{self.instance}", "--wipe"]
        if self.sysid is not None:
            cmd += ["--sysid", str(int(self.sysid))]
        for k, v in self.params.items():
            cmd += ["-P", f"{k}={v:g}"]
        log = open(self.workdir / "sitl.log", "wb")
        self.proc = subprocess.Popen(cmd, cwd=self.workdir, env=env, stdin=subprocess.DEVNULL,
                                     stdout=log, stderr=subprocess.STDOUT)
        log.close()
        deadline = time.monotonic() + wait_listen_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise SitlError(f"ArduCopter SITL exited at start (code {self.proc.returncode}); "
                                   f"see {self.workdir / 'sitl.log'}")
            if _listening(self.port):
                return self
            time.sleep(0.05)
        self.stop()
        raise SitlError(f"ArduCopter SITL did not listen on {self.port} within {wait_listen_s:g} "
                        "s")

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout_s)

    def __enter__(self) -> "Sitl":
        return self if self.proc is not None else self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def free_instance(first: int = 0, last: int = 49, count: int = 1) -> int:
    """The first instance i in first..last such that none of the TCP ports of instances
    i..i + count - 1 (a fleet's) is listening."""
    for i in range(first, last - count + 2):
        if not any(_listening(5760 + 10 * j + k) for j in range(i, i + count) for k in (0, 2, 3)):
            return i
    what = "are all in use" if count == 1 else f"have no {count} consecutive free ones"
    raise SitlError(f"ArduCopter SITL: instances {first}..{last} {what}")


def _listening(port: int) -> bool:
    """Is something listening on 127.0.0.1:port? (Checked with /proc, not by connecting:
    the first client to connect is the one SITL boots for.)"""
    want = f"0100007F:{port:04X}"
    for table in ("/proc/net/tcp",):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            break
        for ln in lines:
            parts = ln.split()
            if len(parts) > 3 and parts[3] == "0A" and parts[1] in (want, f"00000000:{port:04X}"):
                return True
        return False
    try:  # no /proc: fall back to a bind test (a listener makes the bind fail)
        s = socket.socket()
        s.bind(("127.0.0.1", port))
        s.close()
        return False
    except OSError:
        return True


# ---- wind on a running SITL (MODEL.md section 9) ------------------------------------------
@dataclass(frozen=True)
class SimWind:
    """ArduPilot SITL's simulated wind: speed, the direction it comes FROM, turbulence."""

    speed_mps: float
    from_deg: float
    turbulence_mps: float = 0.0

    @classmethod
    def parse(cls, text: str) -> "SimWind":
        """SPEED,FROM_DEG[,TURB]; FlightOptionsError (one line) when malformed."""
        parts = text.split(",")
        try:
            v = [float(p) for p in parts]
        except ValueError:
            v = []
        if len(v) not in (2, 3) or not all(map(math.isfinite, v)) or v[0] < 0 or (
                len(v) == 3 and v[2] < 0):
            raise FlightOptionsError(f"wind: expected SPEED,FROM_DEG[,TURB] (m/s, degrees, m/s; "
                                     f"speeds >= 0), got {text!r}")
        return cls(v[0], v[1] % 360.0, v[2] if len(v) == 3 else 0.0)

    def params(self) -> dict[str, float]:
        return {"SIM_WIND_SPD": self.speed_mps, "SIM_WIND_DIR": self.from_deg,
                "SIM_WIND_TURB": self.turbulence_mps}

    def as_dict(self) -> dict[str, float]:
        return {"speed_mps": self.speed_mps, "from_deg": self.from_deg,
                "turbulence_mps": self.turbulence_mps}


def set_sim_wind(param: Any, wind: SimWind) -> None:
    """Set SIM_WIND_* through a mavlink.param.Param; an autopilot without SIM_WIND_SPD (not a
    SITL) is refused with FlightOptionsError before anything is changed."""
    if param.get("SIM_WIND_SPD") is None:
        raise FlightOptionsError("wind: the autopilot has no SIM_WIND_SPD parameter (not an "
                                 "ArduPilot SITL); --wind works only on a simulator")
    for name, value in wind.params().items():
        param.set(name, value)
