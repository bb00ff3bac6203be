"""Parquet datasets: the layout, the writer and reader, and taps that record a live stream."""
