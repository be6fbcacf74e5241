"""Test hosts in network namespaces this test run creates itself (multi-host DDS tests).

Each host is a network namespace with one veth joined to a bridge inside a
private "switch" namespace; addresses come from a private /24 that exists only
inside these namespaces, so no packet can leave the machine. Needs root and
iproute2; ``available()`` says whether this machine can do it.
"""
import os
import shutil
import subprocess
import uuid


def available():
    if os.geteuid() != 0 or shutil.which('ip') is None:
        return False
    probe = 'cmprobe' + uuid.uuid4().hex[:6]
    ok = subprocess.run(['ip', 'netns', 'add', probe], capture_output=True).returncode == 0
    if ok:
        subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)
    return ok


def _ip(*args):
    subprocess.run(['ip', *args], check=True, capture_output=True)


class HostNetwork:
    """``with HostNetwork(['gearbox', 'diag', 'rec']) as net: net.popen('gearbox', cmd)``."""

    def __init__(self, names, subnet='10.231.%d.0/24'):
        tag = uuid.uuid4().hex[:5]
        self.prefix = f'cm{tag}'
        self.switch = f'{self.prefix}_sw'
        self.names = list(names)
        third = int(tag, 16) % 200 + 20
        self.addresses = {n: f'10.231.{third}.{i + 1}' for i, n in enumerate(self.names)}
        self.procs = []

    def ns(self, name):
        return f'{self.prefix}_{name}'

    def __enter__(self):
        _ip('netns', 'add', self.switch)
        _ip('-n', self.switch, 'link', 'add', 'br0', 'type', 'bridge')
        _ip('-n', self.switch, 'link', 'set', 'br0', 'up')
        for i, name in enumerate(self.names):
            ns = self.ns(name)
            _ip('netns', 'add', ns)
            _ip('link', 'add', f'eth{i}', 'netns', ns, 'type', 'veth',
                'peer', 'name', f'port{i}', 'netns', self.switch)
            _ip('-n', self.switch, 'link', 'set', f'port{i}', 'master', 'br0')
            _ip('-n', self.switch, 'link', 'set', f'port{i}', 'up')
            _ip('-n', ns, 'addr', 'add', self.addresses[name] + '/24', 'dev', f'eth{i}')
            _ip('-n', ns, 'link', 'set', f'eth{i}', 'up')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            # DDS discovery multicast goes out on the veth, to the private bridge only
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', f'eth{i}')
        return self

    def command(self, name, cmd):
        """``cmd`` prefixed to run inside host ``name``."""
        return ['ip', 'netns', 'exec', self.ns(name), *cmd]

    def popen(self, name, cmd, **kw):
        p = subprocess.Popen(self.command(name, cmd), **kw)
        self.procs.append(p)
        return p

    def __exit__(self, *exc):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
        for name in self.names:
            subprocess.run(['ip', 'netns', 'del', self.ns(name)], capture_output=True)
        subprocess.run(['ip', 'netns', 'del', self.switch], capture_output=True)
