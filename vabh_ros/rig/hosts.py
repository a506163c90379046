"""Two network hosts on one machine for ``vabh bench --topology two-hosts``.

Inside the bench's own loopback-only network namespace (which has no link to
the machine's interfaces), child namespaces are made, each held by a ``sleep``
process started with ``unshare -n`` that dies with the bench: a switch holding
the bridge, and the hosts, each joined to the bridge by a veth:

::

    switch              bridge vabh-br<id>, and the bridge end of every veth
    bench namespace     vabh-s<id> 192.0.2.254/24: the bench's own node on the link
    plant host          vabh-p<id> 192.0.2.1/24  <-veth->  vabh-pb<id> on the bridge
                        plant_simulator, excitation_generator
    controller host     vabh-c<id> 192.0.2.2/24  <-veth->  vabh-cb<id> on the bridge
                        vabh_controller, bag_recorder
    monitor host        (optional) vabh-m<id> 192.0.2.3/24, a third participant

Every link has one end in the switch, so a bench killed outright (SIGKILL)
leaves nothing behind: its holders die with it, and each namespace takes its
ends of the veths with it. 192.0.2.0/24 is the documentation range (RFC 5737);
it exists only inside these namespaces. Commands: ``ip link add ... type
bridge`` and ``ip link add ... type veth peer name ...`` in the switch, ``ip
link set ... netns PID``, then ``nsenter -t PID -n ip addr add / ip link set up
/ ip route add default dev ...`` in each host. Nodes run under ``nsenter -t
PID -n``.

DDS across the link: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` and
``ROS_STATIC_PEERS`` = every host's address (unicast discovery, no reliance on
multicast), and a Fast DDS profile (``FASTRTPS_DEFAULT_PROFILES_FILE``) with
UDPv4 only — shared memory would carry the data past the link and its faults
— and a 10 ms heartbeat, so that a reliable sample lost on the link is resent
after milliseconds, not after the default 3 s.

Link faults on the plant host's veth: random loss with nftables
(``numgen random mod 10000 < P``, both directions), a ``tbf`` rate limit on both
ends, ``ip link set ... down`` for a while. Everything is removed by
:meth:`TwoHosts.close` (and the namespaces vanish with their holder processes),
also when the bench fails or is interrupted.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from vabh_core.errors import VabhError

SUBNET = "192.0.2"
PLANT_ADDR, CONTROLLER_ADDR, MONITOR_ADDR, BENCH_ADDR = (f"{SUBNET}.{i}" for i in (1, 2, 3, 254))
HOST_OF_NODE = {"plant_simulator": "plant", "excitation_generator": "plant",
                "vabh_controller": "controller", "bag_recorder": "controller"}

FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>vabh_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="vabh_two_hosts" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>vabh_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="vabh_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="vabh_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
"""


class HostsError(VabhError):
    """The two-host topology cannot be made (not root, tools missing, ...)."""


def _run(*cmd: str) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise HostsError(f"{' '.join(cmd)}: {r.stderr.strip() or r.stdout.strip()}")


@dataclass
class Host:
    name: str
    addr: str
    dev: str      # its end of the veth, inside the host
    peer: str     # the other end, on the bridge
    holder: subprocess.Popen

    @property
    def pid(self) -> int:
        return self.holder.pid

    def ns(self, *cmd: str) -> list[str]:
        """``cmd`` run inside this host's network namespace."""
        return ["nsenter", "-t", str(self.pid), "-n", *cmd]


def _await_own_namespace(holder: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Until ``unshare -n`` has made its namespace: before, ``nsenter -t <pid> -n`` enters
    ours, and a command meant for the new host lands here (seen under load: the bridge
    made in the bench's namespace, then not found in the switch's)."""
    ours = os.readlink("/proc/self/ns/net")
    end = time.monotonic() + timeout_s
    while True:
        with contextlib.suppress(OSError):
            if os.readlink(f"/proc/{holder.pid}/ns/net") != ours:
                return
        if holder.poll() is not None:
            raise HostsError(f"unshare -n exited with code {holder.returncode}: no namespace")
        if time.monotonic() > end:
            holder.kill()
            raise HostsError(f"unshare -n made no namespace within {timeout_s:g} s")
        time.sleep(0.002)


@dataclass
class TwoHosts:
    """The topology of the module doc; a context manager that removes it on exit."""

    out: Path
    monitor: bool = False
    # the calling process's own end of the link (its address and default route are made
    # in its namespace): False for hosts that need no bench node on the link
    bench_port: bool = True
    tag: str = field(default_factory=lambda: f"{os.getpid() % 100000}")
    hosts: dict[str, Host] = field(default_factory=dict)
    bridge: str = ""
    port: str = ""
    switch: Host | None = None
    faults: list[str] = field(default_factory=list)

    def __enter__(self) -> TwoHosts:
        for tool in ("ip", "nsenter", "unshare"):
            if shutil.which(tool) is None:
                raise HostsError(f"'{tool}' is missing (make setup installs iproute2)")
        if os.geteuid() != 0:
            raise HostsError("two-host topology needs root (CAP_NET_ADMIN) for veth and bridge")
        try:
            self._make()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _make(self) -> None:
        self.switch = self._holder("switch")
        self.bridge = f"vabh-br{self.tag}"
        for cmd in (("ip", "link", "set", "lo", "up"),
                    ("ip", "link", "add", self.bridge, "type", "bridge"),
                    ("ip", "link", "set", self.bridge, "up")):
            _run(*self.switch.ns(*cmd))
        # the bench's own port: its node (the runner) and any local monitor on the link
        if self.bench_port:
            self.port = f"vabh-s{self.tag}"
            self._plug(self.port, f"vabh-sb{self.tag}", os.getpid())
            _run("ip", "addr", "add", f"{BENCH_ADDR}/24", "dev", self.port)
            _run("ip", "link", "set", self.port, "up")
            _run("ip", "route", "add", "default", "dev", self.port)  # multicast: onto the link
        names = [("plant", "p", PLANT_ADDR), ("controller", "c", CONTROLLER_ADDR)]
        if self.monitor:
            names.append(("monitor", "m", MONITOR_ADDR))
        for name, short, addr in names:
            h = self._holder(name, addr, f"vabh-{short}{self.tag}", f"vabh-{short}b{self.tag}")
            self.hosts[name] = h
            self._plug(h.dev, h.peer, h.pid)
            for cmd in (("ip", "link", "set", "lo", "up"),
                        ("ip", "addr", "add", f"{addr}/24", "dev", h.dev),
                        ("ip", "link", "set", h.dev, "up"),
                        ("ip", "route", "add", "default", "dev", h.dev)):
                _run(*h.ns(*cmd))

    @property
    def _switch(self) -> Host:
        if self.switch is None:
            raise HostsError("the two-host topology is closed")
        return self.switch

    def _holder(self, name: str, addr: str = "", dev: str = "", peer: str = "") -> Host:
        """A new network namespace, held by a ``sleep`` that dies with the bench."""
        holder = subprocess.Popen(["unshare", "-n", "sleep", "86400"],
                                  preexec_fn=die_with_parent)
        _await_own_namespace(holder)
        return Host(name, addr, dev, peer, holder)

    def _plug(self, dev: str, peer: str, pid: int) -> None:
        """A veth made in the switch: ``peer`` on the bridge, ``dev`` moved to ``pid``'s
        namespace."""
        sw = self._switch.ns
        _run(*sw("ip", "link", "add", dev, "type", "veth", "peer", "name", peer))
        _run(*sw("ip", "link", "set", peer, "master", self.bridge))
        _run(*sw("ip", "link", "set", peer, "up"))
        _run(*sw("ip", "link", "set", dev, "netns", str(pid)))

    def env(self, base: dict[str, str]) -> dict[str, str]:
        """The DDS environment of every participant on the link (module doc)."""
        profile = self.out / "fastdds_two_hosts.xml"
        profile.write_text(FASTDDS_PROFILE)
        peers = [PLANT_ADDR, CONTROLLER_ADDR, BENCH_ADDR] + ([MONITOR_ADDR] if self.monitor
                                                             else [])
        return {**base, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                "ROS_STATIC_PEERS": ";".join(peers), "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),
                "RMW_FASTRTPS_USE_QOS_FROM_XML": "0"}

    def command(self, node: str, cmd: list[str]) -> list[str]:
        return self.hosts[HOST_OF_NODE[node]].ns(*cmd)

    # ------------------------------------------------------------------ faults
    @property
    def link(self) -> str:
        """The faulty link's name: the plant host's veth."""
        return self.hosts["plant"].dev

    def loss(self, percent: float) -> None:
        """Drop ``percent`` % of the packets in each direction of the plant host's link."""
        h = self.hosts["plant"]
        n = int(round(percent * 100))
        if shutil.which("nft"):
            rules = self.out / "link_loss.nft"
            rules.write_text(
                "table inet vabh {\n"
                f"  chain in {{ type filter hook input priority 0; iifname \"{h.dev}\" "
                f"numgen random mod 10000 < {n} counter drop; }}\n"
                f"  chain out {{ type filter hook output priority 0; oifname \"{h.dev}\" "
                f"numgen random mod 10000 < {n} counter drop; }}\n"
                "}\n")
            _run(*h.ns("nft", "-f", str(rules)))
        elif shutil.which("iptables"):
            for chain, flag in (("INPUT", "-i"), ("OUTPUT", "-o")):
                _run(*h.ns("iptables", "-A", chain, flag, h.dev, "-m", "statistic", "--mode",
                           "random", "--probability", f"{percent / 100:.6f}", "-j", "DROP"))
        else:
            raise HostsError("neither nft nor iptables: make setup installs nftables")
        self.faults.append(f"loss {percent:g} % on {h.dev}")

    def dropped(self) -> int | None:
        """Packets the loss rules dropped so far (nftables counters), None without rules."""
        if not any(f.startswith("loss") for f in self.faults) or not shutil.which("nft"):
            return None
        r = subprocess.run(self.hosts["plant"].ns("nft", "list", "table", "inet", "vabh"),
                           capture_output=True, text=True)
        return sum(int(w) for w in re.findall(r"packets (\d+)", r.stdout))

    def rate(self, bits_per_s: float) -> None:
        """Limit both directions of the plant host's link to ``bits_per_s`` (tbf)."""
        h = self.hosts["plant"]
        spec = ["tbf", "rate", f"{int(bits_per_s)}bit", "burst", "64kb", "latency", "100ms"]
        _run(*h.ns("tc", "qdisc", "add", "dev", h.dev, "root", *spec))
        _run(*self._switch.ns("tc", "qdisc", "add", "dev", h.peer, "root", *spec))
        self.faults.append(f"rate {bits_per_s:g} bit/s on {h.dev}")

    def set_link(self, up: bool) -> None:
        h = self.hosts["plant"]
        _run(*h.ns("ip", "link", "set", h.dev, "up" if up else "down"))

    # ------------------------------------------------------------------ cleanup
    def close(self) -> None:
        """Remove the veths, end the holders (their namespaces go with them)."""
        if self.port:  # at once: a namespace whose holder ended is freed a moment later
            subprocess.run(["ip", "link", "del", self.port], capture_output=True)
        if self.switch is not None:
            for h in self.hosts.values():
                subprocess.run(self.switch.ns("ip", "link", "del", h.peer), capture_output=True)
        for h in [*self.hosts.values(), *([self.switch] if self.switch else [])]:
            if h.holder.poll() is None:
                h.holder.send_signal(signal.SIGKILL)
            with contextlib.suppress(Exception):
                h.holder.wait(timeout=5)
        self.hosts.clear()
        self.switch, self.port = None, ""


def die_with_parent() -> None:
    """In the child: SIGTERM when the bench dies, so no process outlives its run (Linux)."""
    import ctypes

    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
