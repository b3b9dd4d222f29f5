"""The real rig: the NI-DAQ plant bridge (`plant_daq`) behind a small backend interface.

`nidaqmx` (the official NI Python API) is imported only by `NidaqmxBackend`, lazily; the
tests run the same bridge against `FakeDaqBackend`, which records writes, plays inputs
from a simulated plant and injects faults.
"""
