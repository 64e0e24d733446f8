//! One line for an error and its causes, as the binaries print it.

use std::error::Error;

/// The error's message followed by each cause's, joined with `": "`, leaving out a cause whose
/// message the line already holds (error types that show their source in their own message
/// would otherwise print it twice).
pub fn error_line(err: &(dyn Error + 'static)) -> String {
    let mut line = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = c.source();
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Outer(std::io::Error, bool);
    impl std::fmt::Display for Outer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            if self.1 {
                write!(f, "corpus/scenes: {}", self.0)
            } else {
                write!(f, "reading the corpus")
            }
        }
    }
    impl Error for Outer {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn causes_are_joined_once() {
        let io = || std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        assert_eq!(
            error_line(&Outer(io(), true)),
            "corpus/scenes: no such file"
        );
        assert_eq!(
            error_line(&Outer(io(), false)),
            "reading the corpus: no such file"
        );
    }
}
