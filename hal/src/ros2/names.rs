//! ROS 2's rules for the names and numbers a carrier file gives: domain
//! ids, topic and action names, frame ids. Plain data, in every build.

/// The largest ROS domain id: with DDS's default port mapping, 232 is the
/// last domain whose ports fit below 65535 (ROS 2's own rule).
pub const MAX_DOMAIN_ID: u16 = 232;

/// Why a name is not a ROS 2 name or a frame id. Each reads after the
/// name ("`a//b` is not a ROS 2 name: it must not contain ...").
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    #[error("is empty")]
    Empty,
    #[error("must not contain `__`")]
    DoubleUnderscore,
    #[error("must not contain `//` or end with `/`")]
    EmptyToken,
    #[error("`{0}` must not start with a digit")]
    TokenStartsWithDigit(String),
    #[error("may hold letters, digits, `_` and `/` only, got {0:?}")]
    BadCharacter(char),
    #[error("must be absolute (start with `/`)")]
    NotAbsolute,
    #[error("must not start with `/` (tf2 frame ids have none)")]
    FrameStartsWithSlash,
    #[error("may hold printable characters only, got {0:?}")]
    NotPrintable(char),
}

/// Why a ROS name is not one: ROS 2's rules for topic and action names
/// (tokens of letters, digits and `_`, not starting with a digit,
/// separated by single `/`; no `__`; no trailing `/`).
pub fn check_ros_name(name: &str) -> Result<(), NameError> {
    let body = name.strip_prefix('/').unwrap_or(name);
    if body.is_empty() {
        return Err(NameError::Empty);
    }
    if name.contains("__") {
        return Err(NameError::DoubleUnderscore);
    }
    for token in body.split('/') {
        match token.chars().next() {
            None => return Err(NameError::EmptyToken),
            Some(c) if c.is_ascii_digit() => {
                return Err(NameError::TokenStartsWithDigit(token.to_owned()));
            }
            Some(_) => {}
        }
        if let Some(bad) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(NameError::BadCharacter(bad));
        }
    }
    Ok(())
}

/// Why an absolute ROS name (a namespace) is not one: [`check_ros_name`]'s
/// rules, and a leading `/`.
pub fn check_absolute_ros_name(name: &str) -> Result<(), NameError> {
    if !name.starts_with('/') {
        return Err(NameError::NotAbsolute);
    }
    check_ros_name(name)
}

/// Why a frame id is not one: non-empty, no `/` at the start (tf2's
/// rule), printable ASCII without spaces.
pub fn check_frame_id(frame: &str) -> Result<(), NameError> {
    if frame.is_empty() {
        return Err(NameError::Empty);
    }
    if frame.starts_with('/') {
        return Err(NameError::FrameStartsWithSlash);
    }
    if let Some(bad) = frame.chars().find(|c| !c.is_ascii_graphic()) {
        return Err(NameError::NotPrintable(bad));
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
        assert_eq!(
            check_absolute_ros_name("robot1"),
            Err(NameError::NotAbsolute)
        );
        assert_eq!(check_absolute_ros_name("/robot1"), Ok(()));
        assert_eq!(
            check_ros_name("a//b").map_err(|e| e.to_string()),
            Err("must not contain `//` or end with `/`".to_owned())
        );
    }
}
