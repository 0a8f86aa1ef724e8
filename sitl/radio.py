"""The radio between the ground station and one blimp, one Channel per direction: each write is cut
into frames (the radio's air frames or UDP datagrams); a frame waits for the channel (bandwidth =
bytes per second, first come first served), is lost with a fixed probability, and arrives after
the latency plus a uniform jitter, never before the frame sent ahead of it (a serial link keeps
order). Bytes beyond the sender's buffer are dropped. Presets in sitl.params.RADIO_PRESETS.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from sitl.params import RadioParams


class Channel:
    """One direction of a link. Times are integer microseconds of simulated time."""

    def __init__(self, params: RadioParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self._free_at_us = 0          # when the transmitter finishes its current frame
        self._last_arrival_us = 0
        self._queue: deque[tuple[int, bytes]] = deque()   # (arrival time, frame)
        self.sent_bytes = 0
        self.lost_frames = 0
        self.dropped_bytes = 0
        self.delivered_bytes = 0

    def send(self, now_us: int, data: bytes) -> None:
        p = self.params
        for start in range(0, len(data), p.frame_bytes):
            frame = bytes(data[start:start + p.frame_bytes])
            begin = max(now_us, self._free_at_us)
            backlog_s = (begin - now_us) * 1e-6
            if math.isfinite(p.bytes_per_s) and backlog_s * p.bytes_per_s + len(frame) > \
                    p.buffer_bytes:
                self.dropped_bytes += len(frame)
                continue
            air_us = 0 if math.isinf(p.bytes_per_s) else int(math.ceil(
                len(frame) / p.bytes_per_s * 1e6))
            self._free_at_us = begin + air_us
            self.sent_bytes += len(frame)
            lost = p.loss > 0.0 and self.rng.random() < p.loss
            jitter_us = int(self.rng.random() * p.jitter_s * 1e6) if p.jitter_s > 0 else 0
            if lost:
                self.lost_frames += 1
                continue
            arrival = max(self._free_at_us + int(round(p.latency_s * 1e6)) + jitter_us,
                          self._last_arrival_us)
            self._last_arrival_us = arrival
            self._queue.append((arrival, frame))

    def receive(self, now_us: int) -> bytes:
        """Every byte that has arrived by now_us, in order."""
        out = []
        while self._queue and self._queue[0][0] <= now_us:
            out.append(self._queue.popleft()[1])
        data = b"".join(out)
        self.delivered_bytes += len(data)
        return data

    def next_arrival_us(self) -> int | None:
        return self._queue[0][0] if self._queue else None


class RadioLink:
    """Both directions between the ground station and one blimp."""

    def __init__(self, params: RadioParams, rng: np.random.Generator):
        up, down = rng.spawn(2)
        self.params = params
        self.uplink = Channel(params, up)       # ground station -> blimp
        self.downlink = Channel(params, down)   # blimp -> ground station
