"""Byte transports of a MAVLink link: UDP (in/out), TCP client, serial; non-blocking.

URLs (the pymavlink spellings):

* ``udpin:HOST:PORT`` binds HOST:PORT (PORT 0: any free port, see :attr:`UdpTransport.local_address`)
  and locks onto the first address (ip, port) the link accepted a message of its
  autopilot from: from then on only that address is answered and listened to, for the
  life of the transport. Datagrams from any other address are read (to be counted) but
  never become the peer, so a sender on another port that claims the autopilot's
  system id gets nothing and is never heard. An autopilot that comes back on another
  port (a reboot of a UDP client with an ephemeral port) therefore needs a restart of
  the link's owner: the safe side, since the old link's loss has sent the failsafe.
* ``udpout:HOST:PORT`` sends to HOST:PORT from an ephemeral port and reads replies.
* ``tcp:HOST:PORT`` connects as a client, reconnecting after failures.
* ``serial:DEVICE[:BAUD]`` (pyserial, imported on use; 57600 baud by default).

A datagram transport delivers whole datagrams (each parsed on its own, so a malformed
one cannot swallow the next); a stream transport delivers chunks of one byte stream.
"""

from __future__ import annotations

import socket
from typing import Any, Protocol

#: Largest UDP payload read at once (bytes); a MAVLink 2 frame is at most 280 bytes.
UDP_MAX_PACKET = 65535
#: Reads per :meth:`read` call, so one flood cannot starve the caller's loop.
MAX_READS_PER_CALL = 256
#: Seconds between TCP reconnect attempts.
TCP_RECONNECT_PERIOD = 1.0
DEFAULT_BAUD = 57600

Address = tuple[str, int]


class LinkError(RuntimeError):
    """A transport that cannot be opened or written."""


class Transport(Protocol):
    datagram: bool

    def accepts_peer(self, address: Any) -> bool: ...

    def adopt_peer(self, address: Any) -> None: ...

    def read(self) -> list[tuple[bytes, Any]]: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class UdpTransport:
    """UDP socket; ``udpin`` learns its peer, ``udpout`` has a fixed one."""

    datagram = True

    def __init__(self, mode: str, host: str, port: int) -> None:
        self.mode = mode
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.setblocking(False)
        self.peer: Address | None = None
        try:
            if mode == 'udpin':
                self.socket.bind((host, port))
            else:
                self.socket.bind(('127.0.0.1' if host.startswith('127.') else '', 0))
                self.peer = (socket.gethostbyname(host), port)
        except OSError as exc:
            self.socket.close()
            raise LinkError(f'{mode}:{host}:{port}: {exc}') from None

    @property
    def local_address(self) -> Address:
        host, port = self.socket.getsockname()[:2]
        return host, port

    def accepts_peer(self, address: Any) -> bool:
        """Whether a message from ``address`` may come from the peer: the udpout
        destination, the locked udpin address, or (udpin, not locked yet) anyone."""
        return address == self.peer or (self.mode == 'udpin' and self.peer is None)

    def adopt_peer(self, address: Any) -> None:
        """udpin: lock onto ``address`` if no peer is locked yet; otherwise nothing changes."""
        if self.mode == 'udpin' and self.peer is None:
            self.peer = address

    def read(self) -> list[tuple[bytes, Any]]:
        chunks = []
        for _ in range(MAX_READS_PER_CALL):
            try:
                data, address = self.socket.recvfrom(UDP_MAX_PACKET)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            chunks.append((data, address))
        return chunks

    def write(self, data: bytes) -> None:
        if self.peer is None:
            return  # udpin before the autopilot spoke: nobody to answer yet
        try:
            self.socket.sendto(data, self.peer)
        except OSError as exc:
            raise LinkError(f'send to {self.peer}: {exc}') from None

    def close(self) -> None:
        self.socket.close()


class TcpTransport:
    """TCP client that reconnects (call :meth:`read` regularly)."""

    datagram = False

    def __init__(self, host: str, port: int, clock: Any) -> None:
        self.address = (host, port)
        self.clock = clock
        self.socket: socket.socket | None = None
        self._next_attempt = 0.0
        self.last_error = ''
        self._connect()

    def _connect(self) -> None:
        now = self.clock()
        if now < self._next_attempt:
            return
        self._next_attempt = now + TCP_RECONNECT_PERIOD
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.settimeout(TCP_RECONNECT_PERIOD)
        try:
            sock.connect(self.address)
        except OSError as exc:
            sock.close()
            self.last_error = f'connect {self.address}: {exc}'
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.socket = sock

    def accepts_peer(self, address: Any) -> bool:
        return True

    def adopt_peer(self, address: Any) -> None:
        return None

    def read(self) -> list[tuple[bytes, Any]]:
        if self.socket is None:
            self._connect()
            return []
        chunks = []
        for _ in range(MAX_READS_PER_CALL):
            try:
                data = self.socket.recv(UDP_MAX_PACKET)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self._drop(str(exc))
                break
            if not data:
                self._drop('closed by peer')
                break
            chunks.append((data, self.address))
        return chunks

    def _drop(self, reason: str) -> None:
        self.last_error = f'tcp {self.address}: {reason}'
        if self.socket is not None:
            self.socket.close()
        self.socket = None

    def write(self, data: bytes) -> None:
        if self.socket is None:
            raise LinkError(self.last_error or 'not connected')
        try:
            self.socket.sendall(data)
        except OSError as exc:
            self._drop(str(exc))
            raise LinkError(self.last_error) from None

    def close(self) -> None:
        if self.socket is not None:
            self.socket.close()


class SerialTransport:
    """Serial port through pyserial (imported here: only serial links need it)."""

    datagram = False

    def __init__(self, device: str, baud: int) -> None:
        try:
            import serial  # noqa: PLC0415 - optional dependency
        except ImportError:
            raise LinkError('serial links need pyserial (pip install pyserial)') from None
        try:
            self.port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        except (OSError, ValueError) as exc:
            raise LinkError(f'serial {device}: {exc}') from None
        self.device = device

    def accepts_peer(self, address: Any) -> bool:
        return True

    def adopt_peer(self, address: Any) -> None:
        return None

    def read(self) -> list[tuple[bytes, Any]]:
        data = self.port.read(self.port.in_waiting or 1)
        return [(bytes(data), self.device)] if data else []

    def write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except OSError as exc:
            raise LinkError(f'serial {self.device}: {exc}') from None

    def close(self) -> None:
        self.port.close()


def open_transport(url: str, clock: Any) -> UdpTransport | TcpTransport | SerialTransport:
    """The transport of a validated URL (see the module docstring).

    Raises:
        LinkError: the socket or port cannot be opened.
    """
    scheme, _, rest = url.partition(':')
    if scheme == 'serial':
        device, _, baud = rest.rpartition(':') if rest.rpartition(':')[2].isdigit() else (rest, '', '')
        return SerialTransport(device, int(baud) if baud else DEFAULT_BAUD)
    host, _, port = rest.rpartition(':')
    if scheme in ('udpin', 'udpout'):
        return UdpTransport(scheme, host, int(port))
    if scheme == 'tcp':
        return TcpTransport(host, int(port), clock)
    raise LinkError(f'unknown URL scheme {scheme!r}')
