"""What a recording holds: channels, types, counts, duration, rates, metadata, attachments."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from headrig.replay import LogReader


@dataclass
class ChannelSummary:
    topic: str
    ros_type: str
    message_encoding: str
    messages: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float:
        if self.messages < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return 0.0
        return (self.messages - 1) / ((self.last_ns - self.first_ns) / 1e9)


@dataclass
class LogSummary:
    files: list[str]
    truncated: bool
    warnings: list[str]
    profile: str
    library: str
    start_ns: int | None
    end_ns: int | None
    channels: list[ChannelSummary]
    metadata: dict[str, dict[str, str]]
    attachments: list[dict[str, Any]] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def messages(self) -> int:
        return sum(c.messages for c in self.channels)

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "files": self.files,
            "truncated": self.truncated,
            "warnings": self.warnings,
            "profile": self.profile,
            "library": self.library,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": round(self.duration_s, 6),
            "messages": self.messages,
            "channels": [
                {"topic": c.topic, "type": c.ros_type, "encoding": c.message_encoding, "messages": c.messages,
                 "rate_hz": round(c.rate_hz, 3), "first_ns": c.first_ns, "last_ns": c.last_ns}
                for c in self.channels
            ],
            "metadata": self.metadata,
            "attachments": self.attachments,
        }


def summarize(paths: str | Path | list[str | Path]) -> LogSummary:
    """Summarise a recording (one file or the parts of a split one). Indexed files are summarised from their
    statistics; a cut-off file is scanned record by record."""
    reader = LogReader(paths)
    channels: dict[str, ChannelSummary] = {}
    start: int | None = None
    end: int | None = None
    for f in reader.files:
        s = f.summary
        if s is not None and s.statistics is not None:
            counts = s.statistics.channel_message_counts
            for cid, channel in s.channels.items():
                schema = s.schemas.get(channel.schema_id)
                cs = channels.setdefault(channel.topic, ChannelSummary(
                    channel.topic, schema.name if schema else "", channel.message_encoding))
                cs.messages += counts.get(cid, 0)
            if s.statistics.message_count:
                st, en = s.statistics.message_start_time, s.statistics.message_end_time
                start = st if start is None else min(start, st)
                end = en if end is None else max(end, en)
    # indexed files: per-channel first/last are not in the statistics; use the file's span (fast, and
    # exact for channels that run the whole recording). Cut-off files are scanned record by record.
    for f in reader.files:
        s = f.summary
        if s is not None and s.statistics is not None:
            st, en = s.statistics.message_start_time, s.statistics.message_end_time
            for channel in s.channels.values():
                cs = channels[channel.topic]
                if s.statistics.channel_message_counts.get(channel.id, 0):
                    cs.first_ns = st if cs.first_ns is None else min(cs.first_ns, st)
                    cs.last_ns = en if cs.last_ns is None else max(cs.last_ns, en)
            continue
        for rec in f.records(None):
            found = channels.get(rec.topic)
            if found is None:
                found = channels[rec.topic] = ChannelSummary(rec.topic, rec.ros_type, rec.message_encoding)
            cs = found
            cs.messages += 1
            start = rec.log_time_ns if start is None else min(start, rec.log_time_ns)
            end = rec.log_time_ns if end is None else max(end, rec.log_time_ns)
            cs.first_ns = rec.log_time_ns if cs.first_ns is None else min(cs.first_ns, rec.log_time_ns)
            cs.last_ns = rec.log_time_ns if cs.last_ns is None else max(cs.last_ns, rec.log_time_ns)
    first = reader.files[0].contents
    return LogSummary(
        files=[str(p) for p in reader.paths],
        truncated=reader.truncated,
        warnings=list(reader.warnings),
        profile=first.profile or ("ros2" if first.truncated else ""),
        library=first.library,
        start_ns=start,
        end_ns=end,
        channels=sorted(channels.values(), key=lambda c: c.topic),
        metadata=reader.metadata(),
        attachments=[{"name": a.name, "media_type": a.media_type, "bytes": len(a.data)}
                     for a in reader.attachments()],
    )
