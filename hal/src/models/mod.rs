//! Models of the hardware: the arm's kinematics (UR e-Series DH
//! parameters, forward and inverse) and the MAV's takeoff from a gripper
//! (the dip after the release).

pub mod kinematics;
pub mod takeoff;
