//! Frames a live camera lost, from its frame ids and, across a reconnection,
//! from the time the camera was gone. GigE Vision 1.x block ids are 16 bits,
//! 0 is never used and 65535 is followed by 1 (GigE Vision 2.0 §13.6); the
//! ids a stream hands over are unwrapped into one running sequence number.

/// The running count of a camera's frames: ids seen, gaps between them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameIds {
    last_id: Option<u64>,
    /// The first frame's sequence number (its id), once one has been seen.
    first: Option<u64>,
    /// The sequence number of the last frame (gaps included).
    pub seq: u64,
    /// Frames missing between consecutive ids, and across reconnections.
    pub lost: u64,
    /// Ids that went backwards within a connection (a camera that restarted
    /// its counter): the sequence goes on from there.
    pub restarts: u64,
    /// Seconds without frames across reconnections, from the last frame
    /// before each outage to the first after it (reopening included).
    pub outage_s: f64,
    /// The part of `lost` counted for those outages.
    pub outage_lost: u64,
}

/// The largest 16-bit block id; the next one is 1.
const WRAP: u64 = 0xFFFF;
/// How close to the wrap an id must be for a jump back to be the wrap.
const NEAR: u64 = 1024;

impl FrameIds {
    /// Take the next frame's id; returns its sequence number.
    pub fn see(&mut self, id: u64) -> u64 {
        let gap = match self.last_id {
            None if self.first.is_none() => {
                self.first = Some(id);
                self.seq = id;
                self.last_id = Some(id);
                return id;
            }
            // The first frame after a reconnection follows the outage's count.
            None => 0,
            Some(last) if id > last => id - last - 1,
            // 16-bit wrap: ..., 65534, 65535, 1, 2, ... (a jump back of
            // more than `NEAR` frames is a restarted counter instead).
            Some(last) if last <= WRAP && last > WRAP - NEAR && (1..NEAR).contains(&id) => (WRAP - last) + (id - 1),
            Some(_) => {
                self.restarts += 1;
                0
            }
        };
        self.lost += gap;
        self.seq += gap + 1;
        self.last_id = Some(id);
        self.seq
    }

    /// Frames the camera numbered from the first one seen to the last
    /// (outages at their estimated length included): delivered, passed over or lost.
    pub fn numbered(&self) -> u64 {
        self.first.map_or(0, |f| self.seq - f + 1)
    }

    /// The camera went away for `gone_s` seconds at `fps` frames a second:
    /// the frames it would have sent count as lost, and the next id starts
    /// a new count (a restarted camera numbers from its own start).
    pub fn reconnected(&mut self, gone_s: f64, fps: f64) {
        let missed = if gone_s.is_finite() && fps.is_finite() && gone_s > 0.0 && fps > 0.0 {
            self.outage_s += gone_s;
            // The frame at each end arrived; those between did not.
            ((gone_s * fps).round() as u64).saturating_sub(1)
        } else {
            0
        };
        self.lost += missed;
        self.outage_lost += missed;
        self.seq += missed;
        self.last_id = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consecutive_ids_lose_nothing_and_gaps_count() {
        let mut f = FrameIds::default();
        assert_eq!(f.see(7), 7);
        assert_eq!(f.see(8), 8);
        assert_eq!(f.lost, 0);
        assert_eq!(f.see(11), 11);
        assert_eq!(f.lost, 2);
        assert_eq!(f.numbered(), 5);
    }

    #[test]
    fn the_16_bit_wrap_skips_zero() {
        let mut f = FrameIds::default();
        f.see(65534);
        f.see(65535);
        assert_eq!(f.see(1), 65536);
        assert_eq!(f.lost, 0);
        // 65535 -> 3: ids 1 and 2 were lost.
        let mut g = FrameIds::default();
        g.see(65535);
        assert_eq!(g.see(3), 65538);
        assert_eq!(g.lost, 2);
    }

    #[test]
    fn an_id_going_back_is_a_restart_not_a_loss() {
        let mut f = FrameIds::default();
        f.see(40000);
        assert_eq!(f.see(12), 40001);
        assert_eq!((f.lost, f.restarts), (0, 1));
    }

    #[test]
    fn an_outage_counts_the_frames_the_camera_would_have_sent() {
        let mut f = FrameIds::default();
        f.see(100);
        // Gone 1 s at 30 frames/s: the next frame is the 30th after the last,
        // 29 between them lost.
        f.reconnected(1.0, 30.0);
        assert_eq!(f.see(5), 130);
        assert_eq!(f.lost, 29);
        assert_eq!(f.see(6), 131);
        assert_eq!(f.numbered(), 32);
        f.reconnected(f64::NAN, 30.0);
        assert_eq!(f.lost, 29);
        f.reconnected(0.5, 30.0);
        assert_eq!((f.lost, f.outage_s, f.outage_lost), (43, 1.5, 43));
        f.see(9);
        f.see(12);
        assert_eq!((f.lost, f.outage_lost), (45, 43));
    }
}
