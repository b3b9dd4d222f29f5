"""The interface contract of pam-rigs: topic names, message types, QoS, units, config schema.

Every other package imports this one; this one imports none of them.
"""
