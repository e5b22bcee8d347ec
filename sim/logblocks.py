"""Log blocks of one drone (port 5, log.c): create/append/start/stop/delete/reset and the periodic data packets."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from sim.crtp import Packet, Port
from sim.toc import LOG_FORMATS, LOG_TOC, LOG_VARIABLES, MAX_LOG_BLOCKS

_SETTINGS, _DATA = 1, 2  # channels (0 is the TOC)
_DELETE, _START, _STOP, _RESET, _CREATE_V2, _APPEND_V2 = 2, 3, 4, 5, 6, 7
ENOENT, E2BIG, ENOMEM, EEXIST = 2, 7, 12, 17
MAX_DATA = 26  # payload bytes of values in one data packet (30 minus block id and u24 timestamp)


@dataclass
class Block:
    """A log block: (variable index, fetch type) pairs, period, and when it next sends."""

    variables: list[tuple[int, int]] = field(default_factory=list)
    period: float = 0.1
    running: bool = False
    next_due: float = 0.0

    @property
    def size(self) -> int:
        """Bytes of values in one data packet."""
        return sum(struct.calcsize(LOG_FORMATS[fetch]) for _, fetch in self.variables)


class LogService:
    """Answers port-5 requests for one drone and produces its log data packets."""

    def __init__(self) -> None:
        self.blocks: dict[int, Block] = {}

    def handle(self, packet: Packet, t: float) -> Packet | None:
        """Reply to a TOC or settings packet received at time `t` (s)."""
        if packet.channel == 0:
            return LOG_TOC.handle(packet)
        if packet.channel != _SETTINGS or not packet.data:
            return None
        cmd, data = packet.data[0], packet.data[1:]
        if cmd == _RESET:
            self.blocks.clear()
            return packet.reply(bytes([_RESET, 0, 0]))
        if not data:
            return None
        block_id = data[0]
        status = self._settings(cmd, block_id, data[1:], t)
        return None if status is None else packet.reply(bytes([cmd, block_id, status]))

    def _settings(self, cmd: int, block_id: int, body: bytes, t: float) -> int | None:
        block = self.blocks.get(block_id)
        if cmd == _CREATE_V2:
            if block is not None:
                return EEXIST
            if len(self.blocks) >= MAX_LOG_BLOCKS:
                return ENOMEM
            return self._add(Block(), block_id, body)
        if cmd == _APPEND_V2:
            return ENOENT if block is None else self._add(block, block_id, body)
        if block is None:
            return ENOENT if cmd in (_DELETE, _START, _STOP) else None
        if cmd == _DELETE:
            del self.blocks[block_id]
            return 0
        if cmd == _START:
            block.period = max(body[0], 1) * 0.01 if body else block.period
            block.running, block.next_due = True, t
            return 0
        if cmd == _STOP:
            block.running = False
            return 0
        return None

    def _add(self, block: Block, block_id: int, body: bytes) -> int:
        variables = list(block.variables)
        for offset in range(0, len(body) - 2, 3):
            type_byte, index = body[offset], struct.unpack_from("<H", body, offset + 1)[0]
            fetch = type_byte & 0x0F
            if index >= len(LOG_VARIABLES) or fetch not in LOG_FORMATS:
                return ENOENT
            variables.append((index, fetch))
        candidate = Block(variables=variables, period=block.period)
        if candidate.size > MAX_DATA:
            return E2BIG
        block.variables = variables
        self.blocks[block_id] = block
        return 0

    def due(self, t: float) -> bool:
        """Whether some running block has to send at time `t`."""
        return any(b.running and b.next_due <= t + 1e-9 for b in self.blocks.values())

    def packets(self, t: float, values: np.ndarray) -> list[Packet]:
        """Data packets of every block due at `t`; `values` holds this drone's value of every log variable."""
        out = []
        stamp = struct.pack("<I", round(t * 1000) & 0xFFFFFF)[:3]
        for block_id, block in self.blocks.items():
            if not block.running or block.next_due > t + 1e-9:
                continue
            payload = bytearray([block_id]) + stamp
            for index, fetch in block.variables:
                fmt = LOG_FORMATS[fetch]
                value = float(values[index])
                payload += struct.pack(fmt, value if fmt in ("<f", "<e") else _to_int(value, fmt))
            out.append(Packet(Port.LOG, _DATA, bytes(payload)))
            block.next_due = max(block.next_due + block.period, t + 0.5 * block.period)
        return out


def _to_int(value: float, fmt: str) -> int:
    """Truncate toward zero and saturate to the integer type, like a C cast of an in-range value."""
    bits = 8 * struct.calcsize(fmt)
    low, high = (0, 2**bits - 1) if fmt[1].isupper() else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    return int(min(max(int(value), low), high))
