"""Worker "hosts" as Linux network namespaces: each joined to this one by a veth pair
(here 10.A.I.1, there 10.A.I.2), its own loopback, reaching the servers of this namespace
only over its link. Needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN) and iproute2; `Hosts.allowed`
says why not where they cannot be made."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


class Hosts:
    def __init__(self, n: int):
        tag = os.getpid() % 10000
        self.a = 100 + os.getpid() % 100
        self.names = [f"tsuya{tag}h{i}" for i in range(n)]
        self.links = [f"ts{tag}v{i}" for i in range(n)]

    @staticmethod
    def allowed() -> str | None:
        """None when namespaces can be made here, else the reason they cannot."""
        if shutil.which("ip") is None:
            return "iproute2 (`ip`) is not installed"
        probe = f"tsuyaprobe{os.getpid()}"
        r = _ip("netns", "add", probe, check=False)
        if r.returncode != 0:
            return f"network namespaces are not allowed here ({r.stderr.strip() or r.returncode})"
        _ip("netns", "del", probe, check=False)
        return None

    def here(self, i: int) -> str:
        """This namespace's address on host i's link."""
        return f"10.{self.a}.{i + 1}.1"

    def there(self, i: int) -> str:
        return f"10.{self.a}.{i + 1}.2"

    def prefix(self, i: int) -> list[str]:
        """The command prefix that runs a program on host i."""
        return ["ip", "netns", "exec", self.names[i]]

    def up(self) -> Hosts:
        try:
            for i, (ns, link) in enumerate(zip(self.names, self.links)):
                _ip("netns", "add", ns)
                _ip("link", "add", link, "type", "veth", "peer", "name", link + "p")
                _ip("link", "set", link + "p", "netns", ns)
                _ip("addr", "add", f"{self.here(i)}/24", "dev", link)
                _ip("link", "set", link, "up")
                _ip("-n", ns, "addr", "add", f"{self.there(i)}/24", "dev", link + "p")
                _ip("-n", ns, "link", "set", link + "p", "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except BaseException:
            self.down()
            raise
        return self

    def pids(self, i: int) -> list[int]:
        r = _ip("netns", "pids", self.names[i], check=False)
        return [int(x) for x in r.stdout.split()]

    def kill(self, i: int) -> list[int]:
        """Host i dies: every process on it SIGKILLed, its link down."""
        pids = self.pids(i)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        _ip("link", "set", self.links[i], "down", check=False)
        return pids

    def down(self) -> None:
        for i, (ns, link) in enumerate(zip(self.names, self.links)):
            self.kill(i)
            _ip("link", "del", link, check=False)
            _ip("netns", "del", ns, check=False)
