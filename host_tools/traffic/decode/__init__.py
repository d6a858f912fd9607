"""Decoding a log: every frame through the batch decoder, the IMU stream reassembled on
the device's sample counter, gaps marked, written as npz or csv (``decoder``).
"""
