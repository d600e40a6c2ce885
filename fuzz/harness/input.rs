//! Decoding a fuzzer's bytes into arguments: every read succeeds (0 once the bytes run out), and
//! floats come from a palette of edge values (NaN, infinities, zero, negative, tiny, huge) or raw
//! bits, so that short inputs already reach the interesting cases.

pub struct Input<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Input<'a> {
    pub fn new(data: &'a [u8]) -> Input<'a> {
        Input { data, pos: 0 }
    }

    pub fn done(&self) -> bool {
        self.pos >= self.data.len()
    }

    pub fn u8(&mut self) -> u8 {
        let b = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        b
    }

    pub fn bool(&mut self) -> bool {
        self.u8() & 1 == 1
    }

    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }

    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }

    pub fn u64(&mut self) -> u64 {
        (self.u32() as u64) | ((self.u32() as u64) << 32)
    }

    /// Up to `n` raw bytes.
    pub fn bytes(&mut self, n: usize) -> &'a [u8] {
        let start = self.pos.min(self.data.len());
        let end = (start + n).min(self.data.len());
        self.pos = end;
        &self.data[start..end]
    }

    /// A float: an edge value, a value near `typical` (scaled by a small factor), or raw bits.
    pub fn f64_near(&mut self, typical: f64) -> f64 {
        match self.u8() % 24 {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 0.0,
            4 => -0.0,
            5 => -1.0,
            6 => 1e-300,
            7 => 1e300,
            8 => f64::MIN_POSITIVE / 4.0, // subnormal
            9 => f64::MAX,
            10 => 1e-9,
            11 => 1e6,
            12 => -typical,
            13 => f64::from_bits(self.u64()),
            14 => typical * 1e-6,
            15 => typical * 1e6,
            16 => 1.0,
            17 => 0.5,
            // near the typical value: typical * (1 + k/16), k in -8..8, or a small integer
            18 | 19 => typical * (1.0 + (self.u8() as i8 as f64) / 128.0),
            20 => (self.u8() % 8) as f64,
            _ => typical,
        }
    }

    pub fn f64(&mut self) -> f64 {
        self.f64_near(1.0)
    }
}
