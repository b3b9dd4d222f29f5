"""The one-process realtime loop and the guard that keeps the rig safe when that process dies or stalls."""
