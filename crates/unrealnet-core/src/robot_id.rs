//! Robot ids, as every front-end and the config take them.

use crate::error::{Error, Result};

/// Validates a robot id: 1 to 64 characters of `A-Z a-z 0-9 _ -` (it becomes
/// part of Zenoh keys and URLs).
pub fn check_robot_id(id: &str) -> Result<()> {
    let ok = !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            "robot_id",
            format!("`{id}` must be 1 to 64 characters of A-Z, a-z, 0-9, `_` or `-`"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_key_and_url_safe() {
        assert!(check_robot_id("robot_1").is_ok() && check_robot_id("spot-2").is_ok());
        assert!(check_robot_id("a/b").is_err() && check_robot_id("").is_err());
        assert!(check_robot_id(&"a".repeat(65)).is_err() && check_robot_id("r*").is_err());
    }
}
