//! Sealed files: what the Slurm controller and its workers leave for each other on the
//! shared file system (tickets, outcomes, worker errors), authenticated with a key only
//! the two of them hold.
//!
//! The directories those files live in are private to the user (0700), which keeps
//! other users out where the file system honours modes. A seal does not depend on that:
//! each file begins with one line, `dragflow-sealed PURPOSE MAC`, where MAC is blake3's
//! keyed hash, under the run's [`RunKey`], of the purpose, the file's place in the run
//! (its wave directory and task, e.g. `w00003/5`) and the bytes that follow. A file that
//! was written by anyone without the key, altered, or moved to another task's place
//! fails its seal. The key is made fresh for every run from the kernel's random source
//! and reaches the workers in their environment (Slurm hands a job the environment of its
//! `sbatch`), never through the file system.
//!
//! blake3's keyed mode is a MAC by design (a PRF under a 256-bit key), and its hash
//! comparison is constant-time, so nothing here is hand-made cryptography.

use std::io::Read;
use std::path::Path;

/// The environment variable that carries a run's key to its workers (64 hex digits).
pub const KEY_ENV: &str = "DRAGFLOW_RUN_KEY";

/// What a sealed file is; part of the MAC, so a ticket cannot pass as an outcome.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    /// A job for a worker.
    Ticket,
    /// What a worker writes back.
    Outcome,
    /// Why a worker could not run a ticket.
    WorkerError,
}

impl Purpose {
    fn as_str(self) -> &'static str {
        match self {
            Purpose::Ticket => "ticket",
            Purpose::Outcome => "outcome",
            Purpose::WorkerError => "worker-error",
        }
    }
}

/// A run's secret key.
#[derive(Clone)]
pub struct RunKey([u8; 32]);

impl std::fmt::Debug for RunKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never printed: a log line must not give the key away.
        f.write_str("RunKey(..)")
    }
}

impl RunKey {
    /// A fresh key from the kernel's random source.
    pub fn generate() -> Result<RunKey, String> {
        let mut key = [0u8; 32];
        std::fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut key))
            .map_err(|e| format!("reading /dev/urandom for the run's key: {e}"))?;
        Ok(RunKey(key))
    }

    /// The key as [`KEY_ENV`] carries it.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The key from its hex form.
    pub fn from_hex(text: &str) -> Result<RunKey, String> {
        let text = text.trim();
        let bad = || format!("{KEY_ENV} is not 64 hex digits");
        if text.len() != 64 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad());
        }
        let mut key = [0u8; 32];
        for (i, b) in key.iter_mut().enumerate() {
            *b = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        Ok(RunKey(key))
    }

    /// The key from the value [`KEY_ENV`] had in a worker's environment, with a message
    /// that says what to do where Slurm was told not to hand it on.
    pub fn from_env_value(value: Option<&std::ffi::OsStr>) -> Result<RunKey, String> {
        match value {
            Some(v) => RunKey::from_hex(&v.to_string_lossy()),
            None => Err(format!(
                "{KEY_ENV} is not in this job's environment: the controller passes it through \
                 sbatch; a site or `sbatch_args` that sets --export must let it through"
            )),
        }
    }

    fn mac(&self, purpose: Purpose, place: &str, body: &[u8]) -> blake3::Hash {
        let mut h = blake3::Hasher::new_keyed(&self.0);
        // Lengths first, so that no two (purpose, place, body) give the same input.
        for part in [purpose.as_str().as_bytes(), place.as_bytes()] {
            h.update(&(part.len() as u64).to_le_bytes());
            h.update(part);
        }
        h.update(body);
        h.finalize()
    }

    /// `body` with its seal line in front.
    pub fn seal(&self, purpose: Purpose, place: &str, body: &[u8]) -> Vec<u8> {
        let mac = self.mac(purpose, place, body);
        let mut out = format!("{MAGIC} {} {}\n", purpose.as_str(), mac.to_hex()).into_bytes();
        out.extend_from_slice(body);
        out
    }

    /// The body of a sealed file, if its seal holds. The error says why not, in words
    /// that follow the file's name.
    pub fn open<'a>(
        &self,
        purpose: Purpose,
        place: &str,
        file: &'a [u8],
    ) -> Result<&'a [u8], String> {
        let nl = file
            .iter()
            .position(|&b| b == b'\n')
            .filter(|&n| n <= MAX_LINE)
            .ok_or_else(|| "is not sealed by dragflow (no seal line): refused".to_string())?;
        let line = std::str::from_utf8(&file[..nl])
            .map_err(|_| "has a damaged seal line: refused".to_string())?;
        let mut words = line.split(' ');
        let (Some(MAGIC), Some(said), Some(mac), None) =
            (words.next(), words.next(), words.next(), words.next())
        else {
            return Err("is not sealed by dragflow (no seal line): refused".into());
        };
        if said != purpose.as_str() {
            // What it says is not echoed: it is unchecked text from someone else.
            return Err(format!(
                "is sealed for another purpose, not as the {} expected here: refused",
                purpose.as_str()
            ));
        }
        // Lower-case hex only: one spelling per MAC, so that no altered byte passes.
        let canonical =
            mac.len() == 64 && mac.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'));
        let mac = blake3::Hash::from_hex(mac)
            .ok()
            .filter(|_| canonical)
            .ok_or_else(|| "has a damaged seal line: refused".to_string())?;
        let body = &file[nl + 1..];
        // `Hash`'s equality is constant-time.
        if mac != self.mac(purpose, place, body) {
            return Err(
                "fails its seal: it was not written by this run's controller or worker, or was altered or moved since (refused)"
                    .into(),
            );
        }
        Ok(body)
    }
}

/// The first word of a seal line.
const MAGIC: &str = "dragflow-sealed";

/// The longest seal line (the magic, a purpose, 64 hex digits).
const MAX_LINE: usize = 128;

/// The place of a file in its run: its directory's name and its stem (`w00003/5` for
/// `…/w00003/5.outcome.json`), which the controller and the worker both derive from the
/// path.
pub fn place_of(path: &Path) -> String {
    let dir = path
        .parent()
        .and_then(Path::file_name)
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.split('.').next().unwrap_or_default();
    format!("{dir}/{stem}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key() -> RunKey {
        RunKey::generate().unwrap()
    }

    #[test]
    fn a_sealed_file_opens_with_its_key_place_and_purpose_only() {
        let k = key();
        let body = br#"{"index": 3}"#;
        let file = k.seal(Purpose::Ticket, "w00001/3", body);
        assert_eq!(k.open(Purpose::Ticket, "w00001/3", &file).unwrap(), body);
        // Another run's key, another task's place, another purpose: refused.
        let e = key().open(Purpose::Ticket, "w00001/3", &file).unwrap_err();
        assert!(e.contains("fails its seal"), "{e}");
        let e = k.open(Purpose::Ticket, "w00001/4", &file).unwrap_err();
        assert!(e.contains("fails its seal"), "{e}");
        let e = k.open(Purpose::Outcome, "w00001/3", &file).unwrap_err();
        assert!(e.contains("not as the outcome expected here"), "{e}");
    }

    #[test]
    fn every_altered_byte_and_every_truncation_is_refused() {
        let k = key();
        let file = k.seal(Purpose::Outcome, "w00000/0", b"{\"ok\": true}");
        for i in 0..file.len() {
            for bit in 0..8 {
                let mut f = file.clone();
                f[i] ^= 1 << bit;
                assert!(
                    k.open(Purpose::Outcome, "w00000/0", &f).is_err(),
                    "bit {bit} of byte {i}"
                );
            }
        }
        for n in 0..file.len() {
            assert!(k.open(Purpose::Outcome, "w00000/0", &file[..n]).is_err());
        }
        let e = k.open(Purpose::Outcome, "w00000/0", b"{}").unwrap_err();
        assert!(e.contains("not sealed"), "{e}");
    }

    #[test]
    fn the_key_travels_as_hex_and_never_shows_in_debug_output() {
        let k = key();
        let hex = k.to_hex();
        assert_eq!(hex.len(), 64);
        let back = RunKey::from_hex(&hex).unwrap();
        let file = k.seal(Purpose::WorkerError, "w00002/1", b"why");
        assert_eq!(
            back.open(Purpose::WorkerError, "w00002/1", &file).unwrap(),
            b"why"
        );
        assert_ne!(key().to_hex(), hex, "two keys drawn alike");
        assert!(!format!("{k:?}").contains(&hex[..8]));
        for bad in ["", "00", &"g".repeat(64), &"é".repeat(32), &"+0".repeat(32)] {
            assert!(RunKey::from_hex(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn places_come_from_the_wave_directory_and_the_task() {
        assert_eq!(
            place_of(Path::new("/c/tmp/u0/slurm-x/w00003/5.json")),
            "w00003/5"
        );
        assert_eq!(
            place_of(Path::new("/c/tmp/u0/slurm-x/w00003/5.outcome.json")),
            "w00003/5"
        );
        assert_eq!(place_of(Path::new("w00003/5.error")), "w00003/5");
    }
}
