"""Node configuration: defaults in code, overrides from a YAML or JSON file; bad keys are named."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration file or value that cannot be used; the message names the file and key."""


@dataclass(frozen=True)
class TxBudgetConfig:
    max_frames_per_cycle: int = 24
    max_bytes_per_cycle: int = 1024
    max_defer_cycles: int = 2  # event frames (requests, reports) wait at most this long


@dataclass(frozen=True)
class WorkerConfig:
    target: str | None = None  # "module:function" run in the worker process; None: no worker
    init: str | None = None  # "module:function" run once in the worker process
    request_deadline_s: float = 1.0
    hang_timeout_s: float = 5.0
    requery_period_s: float = 2.0


@dataclass(frozen=True)
class NodeConfig:
    address: int = 1
    cycle_hz: float = 10.0
    validity_periods: int = 10
    health_period_cycles: int = 10
    counter_max_gap: int = 15
    # frames the receive task verifies and decodes per cycle, after the acceptance filter (a CAN
    # controller's FIFO behind its ID filter), vehicle bus first; the rest are dropped unread and
    # counted (rx_rejected "rx_overflow"). 256: above the busiest cycle of a 64-CAV lock-step fleet
    # (205 frames a node takes; 48 at 16 CAVs), and 256 handled frames (20-37 us each here) are about
    # the receive task's 10 ms budget.
    rx_max_frames_per_cycle: int = 256
    nominal_bitrate: int = 500_000
    data_bitrate: int = 2_000_000
    v2x_channel_name: str = "vcan0"  # names written into the candump log
    vehicle_channel_name: str = "vcan1"
    fallback_decel_mps2: float = 3.0  # safe stop when ego state or decisions are missing
    role: str = "cav"  # transmit whitelist (firmware_py/can/tx_whitelist.py): cav, cav_text, rsu, observer
    auth: bool = True  # SecOC on cooperation frames; on with no key, the node refuses to start
    key_file: str | None = None  # fleet key file from `uncap keys new`
    sil_key_seed: int | None = None  # simulation and tests only: deterministic keys instead of a file
    task_budgets_ms: dict[str, float] = field(default_factory=lambda: {
        "receive": 10.0, "perceive": 40.0, "bare": 2.0, "spare": 10.0, "fuse": 10.0,
        "plan": 5.0, "act": 2.0, "health": 2.0, "transmit": 5.0})
    tx: TxBudgetConfig = field(default_factory=TxBudgetConfig)
    worker: WorkerConfig = field(default_factory=WorkerConfig)

    @property
    def period_s(self) -> float:
        return 1.0 / self.cycle_hz

    def validate(self) -> "NodeConfig":
        if not 0 <= self.address <= 0xFD:
            raise ConfigError(f"address {self.address} is not a node address (0-253)")
        if not 0 < self.cycle_hz <= 1000:
            raise ConfigError(f"cycle_hz {self.cycle_hz} must be in (0, 1000]")
        if self.rx_max_frames_per_cycle < 4:
            raise ConfigError(f"rx_max_frames_per_cycle {self.rx_max_frames_per_cycle} must be >= 4: "
                              "the vehicle bus alone brings 2 frames a cycle")
        if self.tx.max_frames_per_cycle < 1 or self.tx.max_bytes_per_cycle < 64:
            raise ConfigError("tx budget must allow at least one 64-byte frame per cycle")
        return self


def _build(cls: type, values: dict[str, Any], where: str) -> Any:
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        sub = {"tx": TxBudgetConfig, "worker": WorkerConfig}.get(name) if cls is NodeConfig else None
        if sub is not None:
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: {name} must be a mapping")
            kwargs[name] = _build(sub, value, f"{where}: {name}")
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def load_config(path: Path | str | None, **overrides: Any) -> NodeConfig:
    values: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"cannot read config {path}: {exc.strerror or exc}") from exc
        try:
            loaded = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
        except (json.JSONDecodeError, yaml.YAMLError) as exc:
            raise ConfigError(f"config {path} is not valid {'JSON' if path.suffix == '.json' else 'YAML'}: {exc}") from exc
        if loaded is not None and not isinstance(loaded, dict):
            raise ConfigError(f"config {path} must hold a mapping of keys")
        values.update(loaded or {})
    values.update({k: v for k, v in overrides.items() if v is not None})
    return _build(NodeConfig, values, str(path) if path else "config").validate()
