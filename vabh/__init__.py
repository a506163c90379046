"""The `vabh` command line, on top of vabh_core and vabh_ros."""
