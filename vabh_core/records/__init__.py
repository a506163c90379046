"""Records: the bags of a run (rosbag2 on disk, read and written without rclpy).

=============  ================================================================
``bags``       :class:`~bags.BagWriter`, :func:`~bags.read_run` (a :class:`~bags.Run`
               of :class:`~bags.Signal`), the params document in the metadata,
               :class:`~bags.BagError`
``mcap_fast``  vectorized reader of a whole MCAP file by its indexes
               (:class:`~mcap_fast.NotIndexedError` when it has none)
``mcap_scan``  sequential reader of a file cut short, up to its last whole message
               (:class:`~mcap_scan.TruncatedError`)
=============  ================================================================

Their errors derive from :class:`vabh_core.errors.RecordError`. Depends on
:mod:`vabh_core.errors` only.
"""

__all__ = ["bags", "mcap_fast", "mcap_scan"]
