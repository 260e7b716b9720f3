"""agv_des package."""
