//! The intermediate pixel while compositing: RGBA, or grey and opacity for grey scenes,
//! with the front-to-back "over" step.

/// An intermediate pixel while compositing: RGBA, or grey and opacity.
pub(super) trait Px: Copy + Send + Sync {
    /// Whether only channels 0 and 3 of a sample count.
    const GREY: bool;
    const ZERO: Self;
    /// Front-to-back "over" of premultiplied sample `smp`; returns the new opacity.
    fn over(&mut self, smp: [f32; 4]) -> f32;
    /// Multiplies the colour (not the opacity) by `c`.
    fn scale_colour(&mut self, c: f32);
    /// The pixels as grey ones, when they are ([`Self::GREY`]).
    fn as_grey(px: &mut [Self]) -> Option<&mut [Grey]>;
}

pub(super) type Rgba = [f32; 4];
pub(super) type Grey = [f32; 2];

impl Px for Rgba {
    const GREY: bool = false;
    const ZERO: Self = [0.0; 4];
    #[inline(always)]
    fn over(&mut self, smp: [f32; 4]) -> f32 {
        let tr = 1.0 - self[3];
        for c in 0..4 {
            self[c] += tr * smp[c];
        }
        self[3]
    }
    #[inline(always)]
    fn scale_colour(&mut self, c: f32) {
        self[0] *= c;
        self[1] *= c;
        self[2] *= c;
    }
    fn as_grey(_: &mut [Self]) -> Option<&mut [Grey]> {
        None
    }
}

impl Px for Grey {
    const GREY: bool = true;
    const ZERO: Self = [0.0; 2];
    #[inline(always)]
    fn over(&mut self, smp: [f32; 4]) -> f32 {
        let tr = 1.0 - self[1];
        self[0] += tr * smp[0];
        self[1] += tr * smp[3];
        self[1]
    }
    #[inline(always)]
    fn scale_colour(&mut self, c: f32) {
        self[0] *= c;
    }
    #[inline(always)]
    fn as_grey(px: &mut [Self]) -> Option<&mut [Grey]> {
        Some(px)
    }
}
