//! Numbers in file and folder names: frames and cameras are numbered there.

/// The last number in a name (`cam03_json` -> 3, `cam03_000000000041_keypoints.json` -> 41).
pub(crate) fn last_number(s: &str) -> Option<usize> {
    let digits: Vec<(usize, char)> = s.char_indices().filter(|(_, c)| c.is_ascii_digit()).collect();
    let &(end, _) = digits.last()?;
    let mut start = end;
    let b = s.as_bytes();
    while start > 0 && b[start - 1].is_ascii_digit() {
        start -= 1;
    }
    s[start..=end].parse().ok()
}
