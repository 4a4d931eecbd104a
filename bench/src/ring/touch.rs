//! The per-hop cache footprint of `--touch`: one byte written per 64-byte line.

use super::LINE;

/// The per-hop cache footprint of `--touch`.
pub(super) struct Touch(Vec<u8>);

impl Touch {
    pub(super) fn new(bytes: usize) -> Touch {
        let mut t = Touch(vec![0; bytes]);
        // Fault every page in before the first round.
        t.hop(1);
        t
    }

    /// Writes one byte per 64-byte line of the buffer.
    #[inline]
    pub(super) fn hop(&mut self, round: usize) {
        if self.0.is_empty() {
            return;
        }
        let v = round as u8;
        for b in self.0.iter_mut().step_by(LINE) {
            *b = v;
        }
        // The writes must happen although nothing reads them.
        std::hint::black_box(&mut self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn touch_writes_one_byte_per_line() {
        let mut t = Touch::new(200);
        t.hop(7);
        let written: Vec<usize> = (0..200).filter(|&i| t.0[i] == 7).collect();
        assert_eq!(written, vec![0, 64, 128, 192]);
    }
}
