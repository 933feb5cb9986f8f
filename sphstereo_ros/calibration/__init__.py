"""Self-calibration of the rig's relative rotation from the orthogonal flow channel
(docs/calibration.md)."""
