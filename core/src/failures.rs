//! The tally of failed evaluations by reason, so that a run where every evaluation fails
//! (or many do) says why: the first failure's message and how many failed for each reason.

use std::collections::BTreeMap;

/// Distinct reasons kept; further ones are counted under [`OTHER`].
const MAX_REASONS: usize = 8;
/// Longest reason kept, in characters.
const MAX_REASON_CHARS: usize = 160;
/// The reason of failures past [`MAX_REASONS`] distinct ones.
pub const OTHER: &str = "(other reasons)";

/// Failed evaluations: the first one's message and a count per reason.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Failures {
    /// The message of the first failure recorded (under parallel evaluation, of one of
    /// the first).
    pub first: Option<String>,
    /// Failures per reason: the message with its specifics taken out ([`reason`]).
    pub by_reason: BTreeMap<String, u64>,
}

impl Failures {
    /// Count one failure with message `msg`.
    pub fn record(&mut self, msg: &str) {
        if self.first.is_none() {
            self.first = Some(msg.to_string());
        }
        let r = reason(msg);
        let key =
            if self.by_reason.contains_key(&r) || self.by_reason.len() < MAX_REASONS { r } else { OTHER.to_string() };
        *self.by_reason.entry(key).or_insert(0) += 1;
    }

    /// Total failures counted.
    pub fn total(&self) -> u64 {
        self.by_reason.values().sum()
    }

    /// One line per reason, most frequent first: `  500 × reason`.
    pub fn tally(&self) -> String {
        let mut rows: Vec<(&String, &u64)> = self.by_reason.iter().collect();
        rows.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
        rows.iter().map(|(r, n)| format!("  {n} × {r}")).collect::<Vec<_>>().join("\n")
    }
}

impl std::fmt::Display for Failures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.first {
            None => write!(f, "no evaluation failed"),
            Some(first) => write!(f, "first failure: {first}\nfailures by reason:\n{}", self.tally()),
        }
    }
}

/// The reason of a failure message: its specifics taken out, so that failures of one kind
/// count together. Context after the first `;` (restarts, a program's stderr), parenthesised
/// remarks and back-quoted values are dropped, numbers become `#`.
pub fn reason(msg: &str) -> String {
    let head = msg.split(';').next().unwrap_or(msg);
    let mut out = String::with_capacity(head.len());
    let (mut paren, mut quoted, mut in_number) = (0usize, false, false);
    for c in head.chars() {
        match c {
            '`' => {
                if !quoted && paren == 0 {
                    out.push_str("`…`");
                }
                quoted = !quoted;
                in_number = false;
            }
            _ if quoted => {}
            '(' => paren += 1,
            ')' if paren > 0 => paren -= 1,
            _ if paren > 0 => {}
            _ if c.is_ascii_digit() || (in_number && matches!(c, '.' | 'e' | 'E' | '+' | '-')) => {
                if !in_number {
                    out.push('#');
                    in_number = true;
                }
            }
            _ => {
                in_number = false;
                out.push(c);
            }
        }
    }
    let words: Vec<&str> = out.split_whitespace().collect();
    let mut r = words.join(" ");
    if r.chars().count() > MAX_REASON_CHARS {
        r = r.chars().take(MAX_REASON_CHARS).collect::<String>() + "…";
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_drop_specifics_and_keep_the_kind() {
        assert_eq!(
            reason("model evaluation failed: plug-in /tmp/v.so: status 3: omega 2.5e-3 out of range"),
            "model evaluation failed: plug-in /tmp/v.so: status #: omega # out of range"
        );
        assert_eq!(
            reason(
                "model evaluation failed: program `python3 a.py`: malformed reply `{x 1}`: expected one line; \
                 the process was stopped (failures so far: 3 timeout)"
            ),
            "model evaluation failed: program `…`: malformed reply `…`: expected one line"
        );
        // Different specifics, one reason; different kinds, two.
        let mut f = Failures::default();
        f.record("model evaluation failed: status 1: negative omega -0.5");
        f.record("model evaluation failed: status 1: negative omega -1.25");
        f.record("log-likelihood is NaN");
        assert_eq!(f.total(), 3);
        assert_eq!(f.by_reason.len(), 2);
        assert_eq!(f.first.as_deref(), Some("model evaluation failed: status 1: negative omega -0.5"));
        assert_eq!(
            f.tally(),
            "  2 × model evaluation failed: status #: negative omega -#\n  1 × log-likelihood is NaN"
        );
    }

    #[test]
    fn reasons_past_the_limit_are_counted_together() {
        let mut f = Failures::default();
        for k in 0..20 {
            f.record(&format!("failure kind {}", char::from(b'a' + k)));
        }
        assert_eq!(f.total(), 20);
        assert_eq!(f.by_reason.len(), MAX_REASONS + 1);
        assert_eq!(f.by_reason[OTHER], 20 - MAX_REASONS as u64);
        assert!(Failures::default().to_string().contains("no evaluation failed"));
    }
}
