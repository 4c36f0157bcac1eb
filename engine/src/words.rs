//! Words for messages a person reads.

/// `n` and the noun, plural unless `n` is 1: "1 view", "3 views".
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn one_is_singular() {
        assert_eq!(super::count(1, "view"), "1 view");
        assert_eq!(super::count(0, "view"), "0 views");
        assert_eq!(super::count(3, "pose"), "3 poses");
    }
}
