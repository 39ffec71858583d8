//! The MuJoCo simulated robot.
