//! Logs that keep their newest entries: a simulator's command log or a model
//! controller's targets must not grow without end over a long run (a soak,
//! a day on the field).

/// Entries a log keeps at least (the newest); it holds at most twice this.
pub const KEEP: usize = 4096;

/// Push `item`, dropping the oldest [`KEEP`] entries when the log is full.
pub fn push_recent<T>(log: &mut Vec<T>, item: T) {
    if log.len() >= 2 * KEEP {
        log.drain(..KEEP);
    }
    log.push(item);
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_log_keeps_its_newest_entries_and_stays_bounded() {
        let mut log = Vec::new();
        for i in 0..10 * super::KEEP {
            super::push_recent(&mut log, i);
            assert!(log.len() <= 2 * super::KEEP);
        }
        assert_eq!(*log.last().unwrap(), 10 * super::KEEP - 1);
        assert!(log.len() >= super::KEEP);
        assert!(
            log.windows(2).all(|w| w[1] == w[0] + 1),
            "in order, none lost in between"
        );
    }
}
