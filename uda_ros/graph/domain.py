"""The ROS 2 environment of one graph run: DDS on this host unless told otherwise, and a private ROS_DOMAIN_ID.

The same rules as scripts/ros_env.sh (which test.sh sources), for `uda-ros graph`: each domain 1..100 (0 is
the default) has a lock file, LOCK_DIR/uda_ros_domain_<id>.lock; a run takes the first free one, counting
from its process id, and holds it (flock) while it runs. The node processes inherit the lock's descriptor
(DomainLock.fd, passed to them), so a domain stays taken while any of them runs. A ROS_DOMAIN_ID set by the
caller is kept, and locked too when it is free; a warning says when another run of this project holds it.
A domain that a parent shell of this project already holds (UDA_ROS_DOMAIN_LOCKED, e.g. demo.sh sourcing
ros_env.sh) is kept as it is.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import MutableMapping
from dataclasses import dataclass
from pathlib import Path

from uda_ros.errors import InputError

DOMAINS = range(1, 101)  # the domains runs choose from; tests' private ones lie above (test/graph_helpers.py)
MAX_DOMAIN = 232  # DDS's highest domain id with the default port mapping
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")
DEFAULTS = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}


@dataclass(frozen=True)
class DomainLock:
    domain: int
    fd: int | None  # the held lock's descriptor (None: not locked here)
    warning: str | None = None


def lock_dir(env: MutableMapping[str, str]) -> Path:
    return Path(env.get("UDA_ROS_LOCK_DIR") or "/tmp")


def lock(directory: Path, domain: int) -> int | None:
    """The descriptor of domain's lock, now held; None when another run holds it or the file cannot be opened."""
    try:
        fd = os.open(directory / f"uda_ros_domain_{domain}.lock", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o666)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    os.set_inheritable(fd, True)
    return fd


def take_domain(env: MutableMapping[str, str]) -> DomainLock:
    """Choose (or keep) env's ROS_DOMAIN_ID, lock it, and set the ROS variables of env that are not set yet."""
    for key, value in DEFAULTS.items():
        env.setdefault(key, value)
    directory = lock_dir(env)
    given = env.get("ROS_DOMAIN_ID", "")
    if given:
        domain = parse_domain(given, "ROS_DOMAIN_ID")
        if env.get("UDA_ROS_DOMAIN_LOCKED") == given:
            held = DomainLock(domain, None)
        elif (fd := lock(directory, domain)) is not None:
            held = DomainLock(domain, fd)
        else:
            held = DomainLock(domain, None, f"ROS_DOMAIN_ID={domain} is in use by another run of this project "
                              f"({directory}/uda_ros_domain_{domain}.lock is locked)")
    elif not (directory.is_dir() and os.access(directory, os.W_OK)):
        domain = os.getpid() % len(DOMAINS) + DOMAINS.start
        held = DomainLock(domain, None, f"{directory} is not a writable directory: ROS_DOMAIN_ID={domain} from the "
                          "process id, unchecked")
    else:
        start = os.getpid() % len(DOMAINS)
        for i in range(len(DOMAINS)):
            domain = DOMAINS[(start + i) % len(DOMAINS)]
            if (fd := lock(directory, domain)) is not None:
                held = DomainLock(domain, fd)
                break
        else:
            raise InputError(f"no free ROS_DOMAIN_ID in {DOMAINS.start}..{DOMAINS.stop - 1} (all locked in "
                             f"{directory}); set ROS_DOMAIN_ID")
    env["ROS_DOMAIN_ID"] = str(held.domain)
    # A script of this project started below this run (and sourcing ros_env.sh) keeps the domain.
    env["UDA_ROS_DOMAIN_LOCKED"] = str(held.domain)
    if held.fd is not None:
        env["UDA_ROS_DOMAIN_LOCK_FD"] = str(held.fd)
    return held


def parse_domain(text: str, what: str = "--domain") -> int:
    if not text.isdigit() or int(text) > MAX_DOMAIN:
        raise InputError(f"{what} {text}: expected 0..{MAX_DOMAIN}")
    return int(text)
