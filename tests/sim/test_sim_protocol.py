"""CRTP details that cflib relies on: framing, TOC items and CRCs, log block errors, memory bounds, params."""

from __future__ import annotations

import struct

import numpy as np

from sim.crtp import MAX_PAYLOAD, Packet, Port
from sim.logblocks import E2BIG, EEXIST, ENOENT, LogService
from sim.memory import EIO, TRAJECTORY_MEMORY_SIZE, MemoryService
from sim.paramservice import ParamService
from sim.swarm import Swarm
from sim.toc import LOG_TOC, LOG_VARIABLES, PARAM_TOC, PARAMS


def test_framing_ignores_link_bits_and_round_trips() -> None:
    packet = Packet.parse(bytes([0x5C | 0x01, 1, 2, 3]))
    assert (packet.port, packet.channel, packet.data) == (Port.LOG, 1, b"\x01\x02\x03")
    assert Packet.parse(packet.encode()) == packet
    assert Packet(Port.LINK, 3).encode() == b"\xff"  # the scan probe's answer


def test_toc_items_fit_a_packet_and_crcs_differ() -> None:
    for toc in (LOG_TOC, PARAM_TOC):
        assert all(3 + len(item) <= MAX_PAYLOAD for item in toc.items)
        assert all(item.count(b"\0") == 2 and item.endswith(b"\0") for item in toc.items)
    assert LOG_TOC.crc != PARAM_TOC.crc
    info = LOG_TOC.handle(Packet(Port.LOG, 0, b"\x03"))
    assert info is not None and struct.unpack("<BHIBB", info.data) == (3, len(LOG_VARIABLES), LOG_TOC.crc, 16, 128)


def test_log_block_errors_cflib_knows() -> None:
    logs = LogService()
    floats = b"".join(struct.pack("<BH", 7, i) for i in range(6))
    assert logs.handle(Packet(Port.LOG, 1, bytes([6, 1]) + floats), 0.0).data == bytes([6, 1, 0])
    assert logs.handle(Packet(Port.LOG, 1, bytes([6, 1]) + floats), 0.0).data == bytes([6, 1, EEXIST])
    assert logs.handle(Packet(Port.LOG, 1, bytes([7, 1]) + floats[:3]), 0.0).data == bytes([7, 1, E2BIG])
    assert logs.handle(Packet(Port.LOG, 1, bytes([6, 2]) + struct.pack("<BH", 7, 999)), 0.0).data[2] == ENOENT
    assert logs.handle(Packet(Port.LOG, 1, bytes([3, 9, 1])), 0.0).data == bytes([3, 9, ENOENT])
    assert logs.handle(Packet(Port.LOG, 1, bytes([3, 1, 5])), 0.0).data == bytes([3, 1, 0])
    values = np.arange(len(LOG_VARIABLES), dtype=float)
    (data,) = logs.packets(0.0, values)
    assert data.data[:4] == bytes([1, 0, 0, 0]) and struct.unpack("<6f", data.data[4:]) == tuple(range(6))
    assert logs.packets(0.02, values) == []  # next one at the block's 50 ms period
    assert len(logs.packets(0.05, values)) == 1
    assert logs.handle(Packet(Port.LOG, 1, bytes([5])), 0.0).data == bytes([5, 0, 0])
    assert logs.blocks == {}


def test_memory_bounds() -> None:
    memory = bytearray(TRAJECTORY_MEMORY_SIZE)
    service = MemoryService(memory)
    ok = service.handle(Packet(Port.MEM, 2, struct.pack("<BI", 0, 4090) + b"abcdef"))
    assert ok is not None and ok.data[-1] == 0 and memory[4090:] == b"abcdef"
    past = service.handle(Packet(Port.MEM, 2, struct.pack("<BI", 0, 4091) + b"abcdef"))
    assert past is not None and past.data[-1] == EIO and memory[4090:] == b"abcdef"
    read = service.handle(Packet(Port.MEM, 1, struct.pack("<BIB", 0, 4090, 6)))
    assert read is not None and read.data[5] == 0 and read.data[6:] == b"abcdef"
    beyond = service.handle(Packet(Port.MEM, 1, struct.pack("<BIB", 0, 4094, 6)))
    assert beyond is not None and beyond.data[5] == EIO


def test_params_read_write_and_read_only() -> None:
    swarm = Swarm(np.zeros((1, 3)))
    params = ParamService(swarm, 0)
    index = {p.full_name: i for i, p in enumerate(PARAMS)}
    mask = index["hlCommander.groupmask"]
    echo = params.handle(Packet(Port.PARAM, 2, struct.pack("<HB", mask, 6)))
    assert echo is not None and echo.data == struct.pack("<HB", mask, 6) and swarm.planners[0].group_mask == 6
    read = params.handle(Packet(Port.PARAM, 1, struct.pack("<H", mask)))
    assert read is not None and read.data == struct.pack("<HBB", mask, 0, 6)
    loco = index["deck.bcLoco"]
    params.handle(Packet(Port.PARAM, 2, struct.pack("<HB", loco, 0)))
    assert params.value("deck.bcLoco") == 1
    assert params.handle(Packet(Port.PARAM, 1, struct.pack("<H", len(PARAMS)))) is None
