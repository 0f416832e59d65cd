"""Shared builders for the play-server tests (imported by the other ``test_web_*`` modules).

Every in-process server of the web tests uses the same partners (the five kinds a server takes, from small
untrained checkpoints written the way training writes them), the same two layouts of different sizes (padded
into one batch) and the same bucket, so the tick compiles once per test process. The checkpoints are written
and loaded once per process (:func:`partners`).
"""

from __future__ import annotations

import contextlib
import json
import secrets
import socket
import tempfile
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import uvicorn

from jaxcook.agents.networks import make_network
from jaxcook.archetypes.playdata import STUDY_FEATURES
from jaxcook.env import Overcooked, make_params
from jaxcook.io.checkpoints import save_checkpoint
from jaxcook.web.app import GracefulServer, create_app
from jaxcook.web.games import GameConfig
from jaxcook.web.partners import load_partner
from jaxcook.web.server import ServerConfig

LAYOUT = "cramped_room"
LAYOUTS = ("cramped_room", "counter_circuit")
BUCKETS = (8,)
_SPECS: dict = {}
_LOADED: list = []
_LOCK = threading.Lock()


def _obs_dim(obs: str) -> int:
    return int(Overcooked(obs=obs).reset(jax.random.PRNGKey(0), make_params(LAYOUT))[0].shape[-1])


def _ppo_checkpoint(path: Path, seed: int) -> Path:
    net = make_network("mlp", hidden=(16, 16))
    params = net.init(jax.random.PRNGKey(seed), jnp.zeros((1, _obs_dim("featurized96")), jnp.float32))
    meta = {"kind": "selfplay", "layout": LAYOUT, "rules": "2019", "obs": "featurized96", "network": "mlp",
            "hidden": [16, 16], "config": {"horizon": 400, "layout": LAYOUT}, "seed": seed, "checkpoint": 0,
            "update": 1, "env_steps": 12800}
    return save_checkpoint(path, params, meta)


def write_partner_files(root: Path) -> dict[str, str]:
    """A self-play run dir, a BC model dir and an AA agent's coop.json (untrained, tiny): spec strings."""
    run = root / "selfplay_run"
    _ppo_checkpoint(run / "population" / "seed0_ckpt0.ckpt", 0)
    _ppo_checkpoint(run / "population" / "seed0_ckpt1.ckpt", 1)
    bc_net = make_network("bc", hidden=(16, 16))
    bc_params = bc_net.init(jax.random.PRNGKey(2), jnp.zeros((1, _obs_dim("featurized62")), jnp.float32))
    save_checkpoint(root / "bc" / "model.ckpt", bc_params,
                    {"kind": "bc", "layout": LAYOUT, "rules": "2019", "obs": "featurized62", "network": "bc",
                     "hidden": [16, 16], "activation": "relu", "split": "train"})
    models = [_ppo_checkpoint(root / "coop" / f"archetype{k}" / "model.ckpt", 10 + k) for k in range(2)]
    coop = root / "coop" / "coop.json"
    coop.write_text(json.dumps({"archetypes": [[4.0, 1.0, 0.0, 2.0], [0.0, 3.0, 5.0, 1.0]],
                                "features": list(STUDY_FEATURES),
                                "models": [{"archetype": k, "model": str(m)} for k, m in enumerate(models)]}))
    return {"ppo": str(run), "bc": str(root / "bc"), "aa": str(coop)}


def partner_specs() -> dict[str, str]:
    """name -> spec, for the shared partner set (files written once per test process)."""
    with _LOCK:
        if not _SPECS:
            root = Path(tempfile.mkdtemp(prefix="jaxcook-web-partners-"))
            _SPECS.update({"scripted": "scripted", "random": "random", **write_partner_files(root)})
        return dict(_SPECS)


def partners():
    """The shared partners (loaded once per process): scripted, random, ppo, bc, aa."""
    specs = partner_specs()
    with _LOCK:
        if not _LOADED:
            _LOADED.extend(load_partner(spec, name=name) for name, spec in specs.items())
        return tuple(_LOADED)


def server_config(db: Path, **game) -> ServerConfig:
    """A config over the shared partners; ``game``: GameConfig fields for games the page starts."""
    defaults = dict(layout=LAYOUT, steps=60, tick_hz=25.0, countdown_s=0.0, grace_s=5.0)
    return ServerConfig(db=db, admin_token=secrets.token_urlsafe(24), partners=partners(), layouts=LAYOUTS,
                        game=GameConfig(**(defaults | game)), buckets=BUCKETS, warm_all=False)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def live_server(config: ServerConfig):
    """A real uvicorn server in a thread of this process (it shares the compiled tick): yields (url, app)."""
    with live_app(create_app(config)) as served:
        yield served


@contextlib.contextmanager
def live_app(app):
    """Serve ``app`` (a play server's or a study's) with uvicorn in a thread of this process: yields (url, app)."""
    port = free_port()
    server = GracefulServer(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", ws_max_size=4096,
                                           ws="websockets-sansio",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.time() + 120
    while not server.started:
        if time.time() > deadline or not thread.is_alive():
            raise RuntimeError("the test server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}", app
    finally:
        server.should_exit = True
        thread.join(timeout=20)


def self_signed_cert(folder: Path, name: str) -> tuple[Path, Path]:
    """A self-signed certificate (PEM) for ``name``, ``localhost`` and 127.0.0.1 and its key, made here with
    the ``cryptography`` package: (cert, key). Its certificate is its own trust anchor (a client's cafile)."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName(name), x509.DNSName("localhost"),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .sign(key, hashes.SHA256()))
    cert_path, key_path = folder / "cert.pem", folder / "key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    return cert_path, key_path


def wait_until(predicate, timeout: float = 20.0, what: str = "condition", every: float = 0.02):
    deadline = time.time() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.time() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        time.sleep(every)


def np_state(state) -> dict:
    return {k: np.asarray(v) for k, v in state.items()}
