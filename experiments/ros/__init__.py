"""ROS bags in and out: record simulated episodes as ROS 2 bags, replay any robot's bag offline.

    scans.py     LaserScan fields (float32, REP 117) from the sim's scans, and their merge into
                 base_link (no ROS library needed); the localization stage's LaserScan front end
    messages.py  ROS 2 Humble messages from CartDock values (``rosbags`` type store)
    record.py    `record`: episodes -> rosbag2 (MCAP) with scans, odometry, TF, estimates, beliefs
    pipeline.py  scans, odometry, /tf_static -> estimates and beliefs: the one path of replay and detect
    replay.py    `replay`: any ROS 1/2 bag -> estimates.csv, beliefs.csv, replay.png, an MCAP bag

Live over DDS (`cartdock ros`, `command.py`):

    idl.py       the ROS 2 message types as Cyclone DDS IDL structs (CDR bytes as rosbags')
    dds.py       a node: a participant on ROS_DOMAIN_ID, readers and writers with ROS 2's QoS
    detect.py    `ros detect`: the pipeline live -> detected_dock_pose, belief, diagnostics
    sim.py       `ros sim`: the env publishing record's messages, /clock, truth; /cmd_vel in
    pid.py       `ros pid`: CartDock's PID on detected_dock_pose -> /cmd_vel
    play.py      a bag's messages over DDS, lock-stepped; latency.py: a bag through a detector process

``messages``, ``record`` and ``replay`` need the optional ``rosbags`` package (``pip install
'cartdock[ros]'``), the live modules also ``cyclonedds`` (``pip install 'cartdock[dds]'``).
Frames follow REP 103 (x forward, y left, z up; angles counter-clockwise) and
REP 105 (map -> odom -> base_link -> laser_J).
"""
