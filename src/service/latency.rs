//! `latency`: the real loop on synthetic input, reported like cyclictest (issue 4).
