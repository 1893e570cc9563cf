"""SLAM back-ends beside the baseline VO: ORB-SLAM3 (optional, GPL-3, in a child process).

Nothing in the core imports this package; only its adapters (``cli/orbslam3.py``,
``nodes/orbslam3.py``, ``sweep --slam orbslam3``) do.  The ``orbslam3`` module itself (PyPI
``orbslam3-python``) is imported only inside the child process of :mod:`.orbslam3_child`.
"""
