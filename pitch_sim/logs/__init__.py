"""logs: the MCAP log format (ROS-free).

Bounds-checked MCAP records (``mcap_records``), the salvage rules for damaged files
(``salvage``) and the last step of reading, each channel's messages in log-time order
(``series_assembly``), the reader (``reader.read_log``), the fixed CDR layouts of the loop's messages
(``cdr_layouts``), the recorder's file writer (``writer``), rosbag2's schema and channel
contents (``rosbag_schema``) and the accounting of what a recording is missing
(``completeness``). May import ``base`` and ``core``.
"""
