"""Evaluation: TAP-Vid metrics and native-pixel precision (`tapvid`), generated scenes with
exact ground truth, procedural or textured from the example clip (`scenes`), the TAP-Vid
DAVIS reader (`davis`), running tracker rows over videos (`runner`) and reporting (`table`)."""
