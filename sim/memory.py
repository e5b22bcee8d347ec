"""The memory subsystem (port 4, crtp_mem.c) of one drone, holding its 4096-byte trajectory memory."""

from __future__ import annotations

import struct

from sim.crtp import Packet

TRAJECTORY_MEMORY_SIZE = 4096  # bytes, firmware TRAJECTORY_MEMORY_SIZE
MEMORY_TYPE_TRAJECTORY = 0x12  # MemoryElement.TYPE_TRAJ
EIO = 5  # status of a failed read or write

_INFO, _READ, _WRITE = 0, 1, 2  # channels
_CMD_INFO_COUNT, _CMD_INFO_DETAILS = 1, 2
_ADDRESS = struct.Struct("<BI")  # memory id, address
_SERIAL = bytes(8)


class MemoryService:
    """Answers memory requests for one drone; memory id 0 is the trajectory memory, the only one."""

    def __init__(self, trajectory_memory: bytearray) -> None:
        self.memories = [(MEMORY_TYPE_TRAJECTORY, trajectory_memory)]

    def handle(self, packet: Packet) -> Packet | None:
        """The reply to one port-4 packet, or None if it needs none."""
        data = packet.data
        if packet.channel == _INFO and data[:1] == bytes([_CMD_INFO_COUNT]):
            return packet.reply(bytes([_CMD_INFO_COUNT, len(self.memories)]))
        if packet.channel == _INFO and len(data) >= 2 and data[0] == _CMD_INFO_DETAILS:
            if data[1] >= len(self.memories):
                return packet.reply(bytes([_CMD_INFO_DETAILS, data[1]]))
            kind, memory = self.memories[data[1]]
            return packet.reply(bytes([_CMD_INFO_DETAILS, data[1], kind]) + struct.pack("<I", len(memory)) + _SERIAL)
        if packet.channel == _READ and len(data) >= _ADDRESS.size + 1:
            mem_id, address = _ADDRESS.unpack_from(data)
            length = data[_ADDRESS.size]
            source = self._memory(mem_id)
            if source is None or address + length > len(source):
                return packet.reply(data[: _ADDRESS.size] + bytes([EIO]))
            return packet.reply(data[: _ADDRESS.size] + bytes([0]) + bytes(source[address : address + length]))
        if packet.channel == _WRITE and len(data) >= _ADDRESS.size:
            mem_id, address = _ADDRESS.unpack_from(data)
            chunk = data[_ADDRESS.size :]
            target = self._memory(mem_id)
            if target is None or address + len(chunk) > len(target):
                return packet.reply(data[: _ADDRESS.size] + bytes([EIO]))
            target[address : address + len(chunk)] = chunk
            return packet.reply(data[: _ADDRESS.size] + bytes([0]))
        return None

    def _memory(self, mem_id: int) -> bytearray | None:
        return self.memories[mem_id][1] if mem_id < len(self.memories) else None
