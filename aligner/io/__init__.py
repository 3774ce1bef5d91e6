"""Every file format aligner reads or writes: master/slave/series CSV, column maps, PX4 ULog, ROS bags, QDR flights, truth.json, chunked row writing, and writing files atomically."""
