"""The daemon's settings: one typed object, validated at start-up, passed in.

Sources, highest first: keyword arguments (the ``fluxprobe serve`` options), environment
variables ``FLUXPROBE_<FIELD>`` (nested fields as JSON, e.g.
``FLUXPROBE_TDC='{"kind": "usb"}'``), the config file (JSON or YAML, the same field
names; ``FLUXPROBE_CONFIG`` or ``config_file=``), the defaults.  Without any of them the
daemon runs on the simulated lab (the fan scene) in ``./fluxprobe-data``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from fluxprobe.errors import InputError
from fluxprobe.lab import LAB_SECTIONS, parse_lab_config
from fluxprobe.probing.mapping_file import read_mapping
from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES, ESTIMATE_RATE_FREQ_PER_S

from .cluster import check_cluster_settings

if TYPE_CHECKING:
    from pydantic.fields import FieldInfo

    from fluxprobe.lab import LabConfig

__all__ = ["Settings", "lab_config", "load_settings"]


class Settings(BaseSettings):
    """Daemon settings (units in the names)."""

    model_config = SettingsConfigDict(env_prefix="FLUXPROBE_", extra="forbid")

    data_dir: Path = Field(Path("fluxprobe-data"), description="SQLite + stores live here")
    host: str = "127.0.0.1"
    port: int = Field(8765, ge=0, le=65535)
    ssl_certfile: Path | None = Field(
        None, description="serve HTTPS with this PEM certificate (chain); with ssl_keyfile"
    )
    ssl_keyfile: Path | None = Field(None, description="the certificate's PEM private key")
    # devices: the sections of a lab config (fluxprobe.lab), validated by lab_config()
    tdc: dict[str, Any] = Field(default_factory=dict)
    galvo: dict[str, Any] = Field(default_factory=dict)
    tdc_settings: dict[str, Any] = Field(default_factory=dict)
    faults: dict[str, Any] = Field(default_factory=dict, description="simulated devices only")
    lab_scene: str | None = Field(None, description="simulated lab scene (None: fan)")
    scan_markers: dict[str, Any] = Field(
        default_factory=dict,
        description="the galvo controller's pixel/line markers on TDC marker inputs (lab config)",
    )
    filter: Literal["none", "red", "green", "blue"] = Field(
        "none", description="colour filter in front of the SPAD (a scan's filter overrides it)"
    )
    sim_paced: bool = Field(True, description="simulated TDC paced in real time")
    devices_enabled: bool = True
    device_start_timeout_s: float = Field(60.0, gt=0)
    device_call_timeout_s: float = Field(30.0, gt=0)
    device_restart_after_crash: bool = True
    flush_interval_s: float = Field(0.5, gt=0)
    # the disk under data_dir (/health, the hardware queue)
    disk_reserve_bytes: int = Field(
        512 * 1024**2, ge=0, description="free space below this: /health says disk 'low'"
    )
    disk_full_bytes: int = Field(
        16 * 1024**2,
        ge=0,
        description="free space at or below this: disk 'full', queued runs wait for space",
    )
    lease_ttl_s: float = Field(900.0, gt=0)
    # jobs
    dask_scheduler_address: str | None = Field(
        None, description="None: in-process cluster; tcp://HOST:PORT or tls://HOST:PORT"
    )
    dask_jobqueue: dict[str, Any] | None = Field(
        None,
        description="a dask-jobqueue cluster instead: {'kind': 'slurm', 'jobs': 2, ...} "
        "(the other keys are the cluster class's arguments; docs/deploy.md)",
    )
    dask_tls_ca_file: Path | None = Field(None, description="Dask TLS: the cluster's CA")
    dask_tls_cert_file: Path | None = Field(None, description="Dask TLS: this client's cert")
    dask_tls_key_file: Path | None = Field(None, description="Dask TLS: its private key")
    dask_allow_plaintext: bool = Field(
        False, description="allow a tcp:// scheduler off loopback (a private network only)"
    )
    dask_no_worker_timeout_s: float = Field(
        60.0, gt=0, description="a running job with no Dask worker for this long fails"
    )
    job_store_url: str | None = Field(
        None,
        description="None: jobs read and write the data dir (one machine); else an fsspec "
        "URL (s3://bucket/prefix, file:///shared/dir) holding job inputs and results; "
        "credentials from the environment",
    )
    job_store_options: dict[str, Any] = Field(
        default_factory=dict,
        description="non-secret fsspec options of job_store_url (e.g. endpoint_url)",
    )
    dask_processes: bool = False
    dask_workers: int = Field(1, ge=1)
    dask_threads_per_worker: int = Field(2, ge=1)
    max_running_jobs: int = Field(1, ge=1)
    max_frequencies: int = Field(
        DEFAULT_MAX_FREQUENCIES, ge=1, description="per job, all pixels"
    )  # the command line's cap too (storage.pipeline): one default for both
    estimate_rate_freq_per_s: float = Field(
        ESTIMATE_RATE_FREQ_PER_S, gt=0, description="for runtime estimates"
    )
    estimate_rate_photon_freq_per_s: float = Field(5e10, gt=0)
    max_runtime_s: float = Field(24 * 3600.0, gt=0)
    cancel_grace_s: float = Field(5.0, gt=0)
    # uploads (POST /datasets)
    max_upload_bytes: int = Field(
        2 * 1024**3, ge=1, description="largest upload request body, bytes (413 beyond)"
    )
    # every other request (413 beyond, before the body is read) and the HTTP server
    max_request_bytes: int = Field(
        1024**2, ge=1024, description="largest request body but uploads, bytes (413 beyond)"
    )
    header_timeout_s: float = Field(
        10.0, gt=0, description="a connection's next request headers must arrive within this"
    )
    body_timeout_s: float = Field(
        30.0,
        gt=0,
        description="a request body must arrive within this of its headers (408 beyond); "
        "an upload's every piece within this of the previous one",
    )
    keep_alive_timeout_s: float = Field(5.0, ge=1, description="idle keep-alive connections")
    shutdown_timeout_s: float = Field(
        3.0, ge=1, description="on SIGTERM, requests still running after this are cut"
    )
    # websocket
    ws_ticket_ttl_s: float = Field(30.0, gt=0)
    ws_max_rate_hz: float = Field(10.0, gt=0, le=100)
    ws_buffer_messages: int = Field(64, ge=4)
    ws_auth_recheck_s: float = Field(
        2.0, gt=0, description="a feed re-checks its token (revoked outside the API) this often"
    )
    log_level: str = "INFO"

    @field_validator("data_dir")
    @classmethod
    def _abs(cls, v: Path) -> Path:
        return Path(v).expanduser().absolute()

    @model_validator(mode="after")
    def _tls_pair(self) -> Settings:
        if (self.ssl_certfile is None) != (self.ssl_keyfile is None):
            raise ValueError("ssl_certfile and ssl_keyfile go together: give both or neither")
        for name in ("ssl_certfile", "ssl_keyfile"):
            p = getattr(self, name)
            if p is not None and not Path(p).is_file():
                raise ValueError(f"{name}: {p} is not a readable file")
        return self

    @model_validator(mode="after")
    def _cluster(self) -> Settings:
        check_cluster_settings(self)
        return self

    @property
    def external_cluster(self) -> bool:
        """Whether jobs run on a cluster outside this process (workers elsewhere)."""
        return bool(self.dask_scheduler_address or self.dask_jobqueue)

    @property
    def tls(self) -> bool:
        """Whether the daemon serves HTTPS (and WSS) itself."""
        return self.ssl_certfile is not None

    @property
    def db_path(self) -> Path:
        return self.data_dir / "fluxprobe.db"


class _FileSource(PydanticBaseSettingsSource):
    def __init__(self, settings_cls: type[BaseSettings], data: dict[str, Any]) -> None:
        super().__init__(settings_cls)
        self.data = data

    def get_field_value(  # pragma: no cover - unused
        self, field: FieldInfo, field_name: str
    ) -> tuple[Any, str, bool]:
        return self.data.get(field_name), field_name, False

    def __call__(self) -> dict[str, Any]:
        return dict(self.data)


def read_config_file(path: str | Path) -> dict:
    """A JSON or YAML mapping of settings fields."""
    return read_mapping(path, what="config", empty_ok=True)


def load_settings(config_file: str | Path | None = None, **overrides: Any) -> Settings:
    """Settings from overrides > ``FLUXPROBE_*`` env > config file > defaults.

    Raises
    ------
    InputError
        Unreadable config or invalid values (one line naming the fields).
    """
    path = config_file or os.environ.get("FLUXPROBE_CONFIG")
    data = read_config_file(path) if path else {}
    overrides = {k: v for k, v in overrides.items() if v is not None}

    class _Settings(Settings):
        @classmethod
        def settings_customise_sources(
            cls,
            settings_cls: type[BaseSettings],
            init_settings: PydanticBaseSettingsSource,
            env_settings: PydanticBaseSettingsSource,
            dotenv_settings: PydanticBaseSettingsSource,
            file_secret_settings: PydanticBaseSettingsSource,
        ) -> tuple[PydanticBaseSettingsSource, ...]:
            return (init_settings, env_settings, _FileSource(settings_cls, data))

    try:
        s = _Settings(**overrides)
    except ValidationError as exc:
        errs = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        raise InputError(f"invalid settings: {errs}") from None
    lab_config(s)  # the lab sections, checked at start-up (InputError: one line)
    return Settings.model_construct(**s.model_dump())


def lab_config(settings: Settings) -> LabConfig:
    """The :class:`fluxprobe.lab.LabConfig` of the daemon's settings.

    The settings carry the lab config's sections under the same names (``tdc``,
    ``galvo``, ``tdc_settings``, ``faults``, ``lab_scene``), so a file for
    ``fluxprobe acquire --config`` is also a ``fluxprobe serve --config``;
    ``sim_paced`` paces a simulated TDC.
    """
    cfg = parse_lab_config(
        {k: getattr(settings, k) for k in LAB_SECTIONS}, what="the daemon's lab settings"
    )
    return cfg.with_overrides(paced=settings.sim_paced) if cfg.simulated_tdc else cfg
