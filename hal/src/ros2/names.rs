//! ROS 2's rules for the names and numbers a carrier file gives: domain
//! ids, topic and action names, frame ids. Plain data, in every build.

/// The largest ROS domain id: with DDS's default port mapping, 232 is the
/// last domain whose ports fit below 65535 (ROS 2's own rule).
pub const MAX_DOMAIN_ID: u16 = 232;

/// Why a ROS name is not one: ROS 2's rules for topic and action names
/// (tokens of letters, digits and `_`, not starting with a digit,
/// separated by single `/`; no `__`; no trailing `/`).
pub fn check_ros_name(name: &str) -> Result<(), String> {
    let body = name.strip_prefix('/').unwrap_or(name);
    if body.is_empty() {
        return Err("is empty".into());
    }
    if name.contains("__") {
        return Err("must not contain `__`".into());
    }
    for token in body.split('/') {
        let mut chars = token.chars();
        match chars.next() {
            None => return Err("must not contain `//` or end with `/`".into()),
            Some(c) if c.is_ascii_digit() => {
                return Err(format!("`{token}` must not start with a digit"));
            }
            Some(_) => {}
        }
        if let Some(bad) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(format!(
                "may hold letters, digits, `_` and `/` only, got {bad:?}"
            ));
        }
    }
    Ok(())
}

/// Why a frame id is not one: non-empty, no `/` at the start (tf2's
/// rule), printable ASCII without spaces.
pub fn check_frame_id(frame: &str) -> Result<(), String> {
    if frame.is_empty() {
        return Err("is empty".into());
    }
    if frame.starts_with('/') {
        return Err("must not start with `/` (tf2 frame ids have none)".into());
    }
    if let Some(bad) = frame.chars().find(|c| !c.is_ascii_graphic()) {
        return Err(format!("may hold printable characters only, got {bad:?}"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_follow_ros_2_rules() {
        for ok in [
            "navigate_to_pose",
            "/amcl_pose",
            "/robot1/navigate_to_pose",
            "a1_b",
        ] {
            assert_eq!(check_ros_name(ok), Ok(()), "{ok}");
        }
        for bad in ["", "/", "a//b", "a/", "1abc", "a__b", "a b", "a-b", "~/x"] {
            assert!(check_ros_name(bad).is_err(), "{bad}");
        }
        assert_eq!(check_frame_id("map"), Ok(()));
        assert!(check_frame_id("/map").is_err());
        assert!(check_frame_id("").is_err());
        assert!(check_frame_id("my map").is_err());
    }
}
