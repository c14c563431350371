"""The readers of `diffsim._importers`: delimited text (`text`), MAT files (`mat`), ROS 2 bags
(`ros2`), the channel-spec syntax they share (`sources`) and the checks of a log's clock
(`clock`)."""
