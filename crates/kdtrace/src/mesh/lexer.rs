//! The lexer that OBJ and MTL files share: logical lines (CR stripped, backslash
//! continuations joined, `#` comments cut), words, and the number parsers.

/// Logical lines of an OBJ or MTL file: CR stripped, backslash continuations joined, `#`
/// comments removed. A lending iterator, so that joined lines can live in a reused buffer.
pub(crate) struct Lines<'a> {
    rest: &'a [u8],
    line_no: usize,
    joined: Vec<u8>,
}

impl<'a> Lines<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Lines {
            rest: bytes,
            line_no: 0,
            joined: Vec::new(),
        }
    }

    /// The physical lines read so far.
    pub(crate) fn lines_read(&self) -> usize {
        self.line_no
    }

    /// The bytes not read yet; they start a logical line.
    pub(crate) fn rest(&self) -> &'a [u8] {
        self.rest
    }

    /// Consumes one physical line of `len` bytes (its line feed included) that the caller
    /// parsed by itself, as [`Lines::next_line`] would have returned it.
    pub(crate) fn consume_line(&mut self, len: usize) {
        self.rest = &self.rest[len..];
        self.line_no += 1;
    }

    /// The next logical line and the 1-based number of the physical line it starts on.
    pub(crate) fn next_line(&mut self) -> Option<(usize, &[u8])> {
        if self.rest.is_empty() {
            return None;
        }
        self.line_no += 1;
        let start = self.line_no;
        let (first, continued) = self.take_physical();
        if !continued {
            return Some((start, strip_comment(first)));
        }
        // Continuations are rare, so only they pay for a copy.
        self.joined.clear();
        self.joined.extend_from_slice(first);
        while !self.rest.is_empty() {
            self.joined.push(b' ');
            self.line_no += 1;
            let (next, more) = self.take_physical();
            self.joined.extend_from_slice(next);
            if !more {
                break;
            }
        }
        Some((start, strip_comment(&self.joined)))
    }

    /// Splits off one physical line; the flag says it ended in a continuation backslash.
    fn take_physical(&mut self) -> (&'a [u8], bool) {
        let rest = self.rest;
        let (mut line, after) = match memchr::memchr(b'\n', rest) {
            Some(i) => (&rest[..i], &rest[i + 1..]),
            None => (rest, &rest[rest.len()..]),
        };
        self.rest = after;
        if let [head @ .., b'\r'] = line {
            line = head;
        }
        match line {
            [head @ .., b'\\'] => (head, true),
            _ => (line, false),
        }
    }
}

/// Cuts a line at the first `#` that starts a word: MTL files put comments after values
/// (`Ka 0.63 0.065 0.05 # Red`), while a `#` inside a name (`usemtl mat#2`) is kept.
pub(crate) fn strip_comment(line: &[u8]) -> &[u8] {
    // Most lines have no `#` at all; finding that out with memchr is cheaper than the loop.
    if memchr::memchr(b'#', line).is_none() {
        return line;
    }
    let mut prev_space = true;
    for (i, &b) in line.iter().enumerate() {
        if b == b'#' && prev_space {
            return &line[..i];
        }
        prev_space = b.is_ascii_whitespace();
    }
    line
}

/// The whitespace-separated words of a line.
pub(crate) fn words(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|w| !w.is_empty())
}

/// Splits a line into its keyword and the rest, the rest trimmed (for names, which may
/// contain spaces).
pub(crate) fn keyword_and_rest(line: &[u8]) -> (&[u8], &[u8]) {
    let line = line.trim_ascii();
    let end = line
        .iter()
        .position(|b| b.is_ascii_whitespace())
        .unwrap_or(line.len());
    (&line[..end], line[end..].trim_ascii())
}

/// A word as text for messages and names (OBJ files are not always valid UTF-8).
pub(crate) fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Parses a float, correctly rounded (fast-float's Eisel–Lemire path, with its exact fallback
/// for the rare inputs that path cannot decide): the reference answers were computed from
/// correctly rounded coordinates, and a parser one ulp off moves hit distances.
pub(crate) fn parse_f32(word: &[u8]) -> Option<f32> {
    fast_float2::parse(word).ok()
}

/// Parses a signed decimal integer, `None` on anything else or on overflow.
pub(crate) fn parse_index(word: &[u8]) -> Option<i64> {
    let (neg, digits) = match word {
        [b'-', rest @ ..] => (true, rest),
        [b'+', rest @ ..] => (false, rest),
        _ => (false, word),
    };
    if digits.is_empty() {
        return None;
    }
    let mut value: i64 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        value = value.checked_mul(10)?.checked_add(i64::from(d - b'0'))?;
    }
    Some(if neg { -value } else { value })
}

/// The first byte that no text file holds (a control character other than tab, line feed,
/// vertical tab, form feed and carriage return), with its 1-based line, if there is one.
///
/// Bytes above 0x7f pass: OBJ and MTL names are often Latin-1 or UTF-8, and either is text.
pub(crate) fn find_binary(bytes: &[u8]) -> Option<(usize, u8)> {
    let bad = |b: u8| (b < 0x20 && !(b'\t'..=b'\r').contains(&b)) || b == 0x7f;
    // Blocks of 64 with a branch-free test that the compiler vectorizes: this runs over every
    // byte of every OBJ, so a byte-at-a-time search would cost as much as the parse of `v`.
    let block = bytes
        .chunks(64)
        .position(|c| c.iter().fold(false, |any, &b| any | bad(b)))?;
    let at = block * 64 + bytes[block * 64..].iter().position(|&b| bad(b))?;
    let line = 1 + memchr::memchr_iter(b'\n', &bytes[..at]).count();
    Some((line, bytes[at]))
}

/// The message for [`find_binary`]'s find.
pub(crate) fn binary_message(byte: u8, format: &str) -> String {
    format!(
        "byte 0x{byte:02x} is not text: this is not a {format} file (a binary file, or a text file damaged)"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comment_only_at_word_start() {
        assert_eq!(strip_comment(b"usemtl mat#2 # note"), b"usemtl mat#2 ");
        assert_eq!(strip_comment(b"#all"), b"");
    }
}
