"""``qpik bench``: qpik against pink and mink on identical problems, in one process.

Scenarios: ``peer`` (pose + posture costs, configuration and velocity limits, on the
Panda), ``seed`` (the chapter's problem: hard pose equality with W, elbow task at
priority 1, limits; both methods), ``scale`` (serial chains of growing size and a
dual-arm model), ``qp`` (the reusable velocity QP against the one-shot function).
"""
