//! Mangled config files never panic the checker, and every problem it
//! reports points inside the file.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SHIPPED: &str = include_str!("../layoutd.toml");
const NASTY: &[char] = &[
    '"', '\'', '[', ']', '=', '.', '{', '}', ',', '#', '\n', '-', '0', 'x', 'é', ' ',
];

fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for _ in 0..rng.random_range(1..=4) {
        let at = rng.random_range(0..chars.len());
        match rng.random_range(0..4) {
            0 => {
                chars.remove(at);
            }
            1 => chars.insert(at, NASTY[rng.random_range(0..NASTY.len())]),
            2 => chars[at] = NASTY[rng.random_range(0..NASTY.len())],
            _ => {
                // Duplicate a whole line somewhere else.
                let s: String = chars.iter().collect();
                let lines: Vec<&str> = s.lines().collect();
                let line = lines[rng.random_range(0..lines.len())].to_string();
                let pos = rng.random_range(0..chars.len());
                for (i, c) in format!("\n{line}\n").chars().enumerate() {
                    chars.insert(pos + i, c);
                }
            }
        }
    }
    chars.into_iter().collect()
}

#[test]
fn mangled_files_are_reported_not_panicked_on() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut accepted, mut refused) = (0, 0);
    for _ in 0..600 {
        let text = mutate(SHIPPED, &mut rng);
        let lines = text.lines().count().max(1);
        match layoutd_config::check_str(&text, "mangled.toml") {
            Ok(c) => {
                accepted += 1;
                assert!(
                    c.validate("mangled").is_ok(),
                    "an accepted config validates"
                );
            }
            Err(errors) => {
                refused += 1;
                assert!(!errors.is_empty());
                for e in &errors {
                    if let Some(l) = e.location {
                        assert!(
                            l.line >= 1 && l.line <= lines + 1,
                            "{e} (file has {lines} lines)\n{text}"
                        );
                        assert!(l.column >= 1);
                    }
                    assert!(e.to_string().starts_with("mangled.toml"), "{e}");
                }
            }
        }
    }
    // Both outcomes occur, so the test exercises both paths.
    assert!(
        accepted > 0 && refused > 0,
        "accepted {accepted}, refused {refused}"
    );
}
