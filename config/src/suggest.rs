//! "Did you mean" suggestions by edit distance.

/// Levenshtein distance over chars (insert, delete, substitute, each cost 1).
pub(crate) fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, ca) in a.chars().enumerate() {
        cur[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != *cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// Folds the differences people make without meaning to: case and `-` for `_`.
fn fold(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c == '-' {
                '_'
            } else {
                c.to_ascii_lowercase()
            }
        })
        .collect()
}

/// The candidate nearest to `word`, if it is near enough to be a likely typo:
/// equal after folding case and dashes, within a third of the word's length
/// in edits, or one contains the other (`baudrate` ->
/// `baud`). Ties go to the first candidate.
pub(crate) fn closest<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<&'a str> {
    let w = fold(word);
    let mut best: Option<(usize, &'a str)> = None;
    for cand in candidates {
        let c = fold(cand);
        let d = if c == w {
            0
        } else {
            let d = edit_distance(&w, &c);
            // A third of the length in edits; none for words under three
            // characters, where any edit is a different word (`a4` is not `a1`).
            let limit = w.chars().count().max(c.chars().count()) / 3;
            let contains = c.len() >= 3 && w.len() >= 3 && (w.contains(&c) || c.contains(&w));
            if d <= limit {
                d
            } else if contains {
                // A containment is a weaker hint than a near spelling.
                limit + 1
            } else {
                continue;
            }
        };
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, cand));
        }
    }
    best.map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("abc", "abc"), 0);
        assert_eq!(edit_distance("distanse_m", "distance_m"), 1);
    }

    #[test]
    fn suggestions() {
        let keys = ["distance_m", "rotation_rad"];
        assert_eq!(closest("distanse_m", keys), Some("distance_m"));
        assert_eq!(closest("Distance-M", keys), Some("distance_m"));
        assert_eq!(closest("rotation", keys), Some("rotation_rad"));
        assert_eq!(closest("speed", keys), None);
        assert_eq!(closest("baudrate", ["port", "baud", "model"]), Some("baud"));
        assert_eq!(closest("MJPEG", ["GREY", "YUYV", "MJPG"]), Some("MJPG"));
        assert_eq!(closest("a4", ["a1", "a2", "a3"]), None);
        assert_eq!(closest("A3", ["a1", "a2", "a3"]), Some("a3"));
    }
}
