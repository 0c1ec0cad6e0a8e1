//! A fixed-length history of observation frames, oldest first, warm from the first frame on: an
//! empty history is filled with copies of the first frame (a resident policy never sees zeros
//! where the robot's past should be).

use std::collections::VecDeque;

#[derive(Debug, Clone)]
pub struct FrameHistory {
    frames: VecDeque<Vec<f32>>,
    length: usize,
    frame_dim: usize,
}

impl FrameHistory {
    pub fn new(length: usize, frame_dim: usize) -> Self {
        FrameHistory { frames: VecDeque::with_capacity(length), length, frame_dim }
    }

    /// Appends the newest frame, dropping the oldest.
    pub fn push(&mut self, frame: Vec<f32>) {
        assert_eq!(frame.len(), self.frame_dim, "frame size");
        if self.frames.is_empty() {
            self.frames.extend(std::iter::repeat_n(frame.clone(), self.length));
        }
        if self.frames.len() == self.length {
            self.frames.pop_front();
        }
        self.frames.push_back(frame);
    }

    /// All frames concatenated, oldest first; empty before the first push.
    pub fn stacked(&self) -> Vec<f32> {
        self.frames.iter().flatten().copied().collect()
    }

    pub fn is_warm(&self) -> bool {
        self.frames.len() == self.length
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_come_out_oldest_first_and_the_first_fills_the_past() {
        let mut h = FrameHistory::new(3, 2);
        h.push(vec![1.0, 1.5]);
        assert_eq!(h.stacked(), vec![1.0, 1.5, 1.0, 1.5, 1.0, 1.5]);
        h.push(vec![2.0, 2.5]);
        h.push(vec![3.0, 3.5]);
        h.push(vec![4.0, 4.5]);
        assert_eq!(h.stacked(), vec![2.0, 2.5, 3.0, 3.5, 4.0, 4.5]);
        assert!(h.is_warm());
    }
}
