//! An observed depth image in millimetres (0 = missing), shared by the instances of an image:
//! what the depth certificate compares rendered depth with.

/// Row-major depth, mm; 0 where the sensor returned nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    pub mm: Vec<f32>,
}

impl DepthMap {
    /// Depth at (u, v), mm (0 = missing; (u, v) must be inside the image).
    #[inline]
    pub fn at(&self, u: u32, v: u32) -> f32 {
        self.mm[(v * self.width + u) as usize]
    }
}
