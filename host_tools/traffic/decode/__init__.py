"""Decoding a log: every frame through the batch decoder, the IMU stream reassembled on
the device's sample counter, gaps marked, written as npz or csv.

- ``decoder``: ``decode_log`` and ``LogDecoder`` (blocks of frames in, per-message
  integrity and decoding, the chunk loop), ``decode_to_arrays``;
- ``counters``: the wrapped IMU Counter unwrapped to the full sample counter;
- ``imu``: IMU reassembly into complete samples, the gap table;
- ``output``: the spool on disk and the npz / csv writers.
"""
