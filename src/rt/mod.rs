//! The realtime loop, its clocks and latency statistics.
