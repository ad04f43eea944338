"""Who may change the twin (ROS-free): signed calibration records and the publisher watch.

``signing``: Ed25519 key files, canonical signing and verification of calibration records,
the unit / engine identity a record is bound to. ``publishers``: the publisher sets of the
plant topics and the refusals the twin reports on /diagnostics. See docs/security.md.
"""
