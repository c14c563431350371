"""Readers of logs made by other software (ROS 2 bags) and the channel-spec syntax they share
with the CSV, TXT and MAT readers of `diffsim._importers`."""
