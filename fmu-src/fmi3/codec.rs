//! A small exact binary codec for FMU states: every f64 is stored as its 8 little-endian bytes,
//! so a serialize/deserialize round trip reproduces the state bit for bit (NaN and infinities too).

pub const MAGIC: &[u8; 8] = b"SDRLYST1";

#[derive(Default)]
pub struct Writer {
    pub buf: Vec<u8>,
}

impl Writer {
    pub fn new() -> Writer {
        Writer { buf: Vec::with_capacity(1024) }
    }
    pub fn u64(&mut self, x: u64) {
        self.buf.extend_from_slice(&x.to_le_bytes());
    }
    pub fn usize(&mut self, x: usize) {
        self.u64(x as u64)
    }
    pub fn f64(&mut self, x: f64) {
        self.u64(x.to_bits())
    }
    pub fn i64(&mut self, x: i64) {
        self.u64(x as u64)
    }
    pub fn bool(&mut self, x: bool) {
        self.buf.push(x as u8)
    }
    pub fn f64s(&mut self, x: &[f64]) {
        self.usize(x.len());
        for v in x {
            self.f64(*v);
        }
    }
    pub fn str(&mut self, s: &str) {
        self.usize(s.len());
        self.buf.extend_from_slice(s.as_bytes());
    }
}

pub struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

pub type CodecResult<T> = std::result::Result<T, String>;

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Reader<'a> {
        Reader { buf, at: 0 }
    }
    fn take(&mut self, n: usize) -> CodecResult<&'a [u8]> {
        if self.buf.len() - self.at < n {
            return Err(format!("serialized FMU state is truncated (needs {} more bytes at offset {})", n, self.at));
        }
        let s = &self.buf[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    pub fn u64(&mut self) -> CodecResult<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    pub fn usize(&mut self) -> CodecResult<usize> {
        let x = self.u64()?;
        if x > (1 << 32) {
            return Err(format!("serialized FMU state is corrupt (length {x})"));
        }
        Ok(x as usize)
    }
    pub fn f64(&mut self) -> CodecResult<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    pub fn i64(&mut self) -> CodecResult<i64> {
        Ok(self.u64()? as i64)
    }
    pub fn u8(&mut self) -> CodecResult<u8> {
        Ok(self.take(1)?[0])
    }
    pub fn bool(&mut self) -> CodecResult<bool> {
        match self.take(1)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(format!("serialized FMU state is corrupt (boolean byte {b})")),
        }
    }
    pub fn f64s(&mut self) -> CodecResult<Vec<f64>> {
        let n = self.usize()?;
        if n * 8 > self.buf.len() - self.at {
            return Err("serialized FMU state is truncated".into());
        }
        (0..n).map(|_| self.f64()).collect()
    }
    pub fn str(&mut self) -> CodecResult<String> {
        let n = self.usize()?;
        let b = self.take(n)?;
        String::from_utf8(b.to_vec()).map_err(|_| "serialized FMU state is corrupt (string)".to_string())
    }
    pub fn magic(&mut self, m: &[u8]) -> CodecResult<()> {
        if self.take(m.len())? != m {
            return Err("this is not a serialized state of this FMU (bad magic)".into());
        }
        Ok(())
    }
    pub fn finish(&self) -> CodecResult<()> {
        if self.at != self.buf.len() {
            return Err(format!("serialized FMU state has {} trailing bytes", self.buf.len() - self.at));
        }
        Ok(())
    }
}
