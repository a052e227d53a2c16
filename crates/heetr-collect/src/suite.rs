use heetr_data::CameraRole;

/// The env-server suite an episode comes from, and what that implies for its metadata.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Suite {
    Metaworld,
    Robosuite,
}

impl Suite {
    /// The env server's suite name (`metaworld`, `robosuite`), also the episodes' `source`.
    pub fn name(self) -> &'static str {
        match self {
            Suite::Metaworld => "metaworld",
            Suite::Robosuite => "robosuite",
        }
    }

    /// The suite's name in messages.
    pub(crate) fn label(self) -> &'static str {
        match self {
            Suite::Metaworld => "Meta-World",
            Suite::Robosuite => "robosuite",
        }
    }

    /// The camera that messages suggest (and the CLI's default).
    pub(crate) fn default_camera(self) -> &'static str {
        match self {
            Suite::Metaworld => "corner",
            Suite::Robosuite => "agentview",
        }
    }

    pub(crate) fn default_control_hz(self) -> f64 {
        match self {
            Suite::Metaworld => 80.0,
            Suite::Robosuite => 20.0,
        }
    }

    pub(crate) fn proprio_names(self) -> &'static [&'static str] {
        match self {
            Suite::Metaworld => &[
                "hand_x",
                "hand_y",
                "hand_z",
                "gripper_open",
                "prev_hand_x",
                "prev_hand_y",
                "prev_hand_z",
                "prev_gripper_open",
            ],
            Suite::Robosuite => &[
                "eef_x",
                "eef_y",
                "eef_z",
                "eef_qx",
                "eef_qy",
                "eef_qz",
                "eef_qw",
                "gripper_q0",
                "gripper_q1",
            ],
        }
    }

    pub(crate) fn action_names(self) -> &'static [&'static str] {
        match self {
            Suite::Metaworld => &["dx", "dy", "dz", "gripper"],
            Suite::Robosuite => &["dx", "dy", "dz", "dax", "day", "daz", "gripper"],
        }
    }

    pub(crate) fn expert(self) -> &'static str {
        match self {
            Suite::Metaworld => "metaworld.policies, goal injected",
            Suite::Robosuite => "heetr_env.robosuite_experts (phase machines on sim state)",
        }
    }

    pub(crate) fn camera_role(self, name: &str) -> CameraRole {
        match (self, name) {
            (Suite::Metaworld, "corner") | (Suite::Robosuite, "agentview") => CameraRole::Primary,
            (Suite::Metaworld, "gripperPOV" | "behindGripper")
            | (Suite::Robosuite, "robot0_eye_in_hand") => CameraRole::Wrist,
            _ => CameraRole::Other,
        }
    }
}
