"""The MCAP format of a run's recording: the channels' JSON Schemas (``schemas``), payload
decoding (``payloads``), ``RunWriter`` (``writer``) and ``read_run`` (``reader``)."""

from runfiles.recording.payloads import Undecodable, decode_payload, undecodable_record
from runfiles.recording.reader import read_run
from runfiles.recording.writer import RunWriter

__all__ = ["RunWriter", "Undecodable", "decode_payload", "read_run", "undecodable_record"]
