"""``maglev-twin log``: a zenoh subscriber that records every sample it receives.

It subscribes to ``<key>`` (default ``maglev/**``) and keeps the ``/state`` and ``/events``
messages; the zenoh callback only decodes and queues, the main thread writes files. Samples
are written per stream (one twin run with one rig and column set), gaps in ``seq`` are reported
at once and in the summary, and a killed logger's recording can be continued (``--resume``).
CSV files are flushed every frame, an MCAP every 0.1 s.

Both formats name the rig's model version (``Frame.version``, "" from an older twin): a CSV
file's first line is ``# rig balls, model 1`` (``server.wire.records.csv_comment``) before its
header, an MCAP state channel has ``rig`` and ``rig_version`` in its metadata; a new version
mid-run starts a new stream (a new CSV file, a new MCAP channel).

The modules, one concern each:

- ``command``: ``RecorderSettings`` (every option of ``log``), its flags, ``record(settings)``;
- ``inbox``: zenoh's threads to the writing thread;
- ``recorder``: ``Logger``, messages to streams, notices and the summary;
- ``gaps``: ``GapTracker``, which samples of each run never arrived;
- ``csv_sink``, ``mcap_sink``: the two file formats;
- ``layout``: the files' names; ``resume``: reading and repairing a recording to continue it.

Importing it loads no ``twin`` (scipy, numba): the logger writes from its first sample.
"""

from server.tools.logger.command import RecorderSettings, add_log_parser, record, run_log
from server.tools.logger.csv_sink import FLUSH_S, CsvSink
from server.tools.logger.gaps import Gap, GapTracker, Observation, RunTrack
from server.tools.logger.layout import Stream, events_path, mcap_parts, recording_files, streams_index
from server.tools.logger.mcap_sink import MCAP_FLUSH_S, McapSink
from server.tools.logger.recorder import Logger
from server.tools.logger.resume import Earlier, ResumeError, scan_csv, scan_mcap
from server.wire.messages import Frame

__all__ = [
    "FLUSH_S", "MCAP_FLUSH_S", "CsvSink", "Earlier", "Frame", "Gap", "GapTracker", "Logger", "McapSink", "Observation",
    "RecorderSettings", "ResumeError", "RunTrack", "Stream", "add_log_parser", "events_path", "mcap_parts", "record",
    "recording_files", "run_log", "scan_csv", "scan_mcap", "streams_index",
]
