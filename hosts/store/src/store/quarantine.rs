//! Episode files without a row: the recorder commits an intent before it creates an episode's
//! file, and [`Store::open`] moves the file of an intent whose row never came into `quarantine/`
//! with a line in its log, instead of deleting it.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use rusqlite::params;

use super::error::{Result, StoreError};
use super::{Quarantined, Store, check_nonempty, now_ms};

impl Store {
    /// The orphaned episode files [`Store::open`] found and moved to quarantine.
    ///
    /// The recorder commits an intent (table `file_intents`) before it creates an episode's
    /// file, and deletes it in the transaction that inserts the episode row. A process that
    /// stops in between (killed, power loss) leaves a file without a row: it holds at most the
    /// MCAP header, no recorded data, but the store never deletes files it did not prove
    /// empty of value. Instead [`Store::open`] moves it into the folder `quarantine/` next to
    /// the file (same filesystem, so the move is an atomic rename; a name taken there gets a
    /// `.1`, `.2`, … suffix), appends one line saying what and why to
    /// `quarantine/quarantine.log`, and reports it here. Delete the folder when satisfied.
    /// Intents whose file was never created, or whose episode row exists, are just cleared.
    pub fn quarantined_on_open(&self) -> &[Quarantined] {
        &self.quarantined_on_open
    }

    /// Commits the intent to create the episode file `path` (see
    /// [`Store::quarantined_on_open`]); [`Store::begin_episode`] clears it.
    pub(crate) fn register_file_intent(&mut self, path: &str) -> Result<()> {
        check_nonempty("episode.mcap_path", path)?;
        self.conn
            .execute(
                "INSERT OR REPLACE INTO file_intents (path, created_at_ms) VALUES (?1, ?2)",
                params![path, now_ms()],
            )
            .map_err(self.sql("register file intent"))?;
        Ok(())
    }

    /// Clears the intent for `path` (after the file was removed again).
    pub(crate) fn clear_file_intent(&mut self, path: &str) -> Result<()> {
        self.conn.execute("DELETE FROM file_intents WHERE path = ?1", [path]).map_err(self.sql("clear file intent"))?;
        Ok(())
    }

    pub(super) fn quarantine_orphans(&mut self) -> Result<Vec<Quarantined>> {
        let intents: Vec<(String, bool)> = {
            let mut stmt = self
                .conn
                .prepare(
                    "SELECT f.path, EXISTS (SELECT 1 FROM episodes e WHERE e.mcap_path = f.path)
                     FROM file_intents f ORDER BY f.path",
                )
                .map_err(self.sql("read file intents"))?;
            let rows = stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?))).map_err(self.sql("read file intents"))?;
            rows.collect::<rusqlite::Result<_>>().map_err(self.sql("read file intents"))?
        };
        let mut moved = Vec::new();
        for (file, has_row) in intents {
            let file_path = PathBuf::from(&file);
            if !has_row && std::fs::symlink_metadata(&file_path).is_ok() {
                moved.push(self.quarantine(&file_path)?);
            }
            self.clear_file_intent(&file)?;
        }
        Ok(moved)
    }

    fn quarantine(&self, file: &Path) -> Result<Quarantined> {
        let dir = file.parent().unwrap_or(Path::new(".")).join("quarantine");
        let name = file.file_name().map(|n| n.to_os_string()).unwrap_or_else(|| "orphan".into());
        let err = |dest: &Path, op| {
            let (path, file, dest) = (self.path.clone(), file.to_path_buf(), dest.to_path_buf());
            move |source| StoreError::Quarantine { path, file, dest, op, source }
        };
        std::fs::create_dir_all(&dir).map_err(err(&dir, "create folder"))?;
        let mut dest = dir.join(&name);
        let mut k = 0;
        while std::fs::symlink_metadata(&dest).is_ok() {
            k += 1;
            let mut n = name.clone();
            n.push(format!(".{k}"));
            dest = dir.join(n);
        }
        let bytes = std::fs::symlink_metadata(file).map(|m| m.len()).unwrap_or(0);
        let log = dir.join("quarantine.log");
        let line = format!(
            "{} moved {} ({bytes} bytes) to {}: the recorder created it for an episode of {} whose row was never \
             committed (the process stopped in between); it holds no committed episode\n",
            now_ms(),
            file.display(),
            dest.display(),
            self.path.display()
        );
        std::fs::rename(file, &dest).map_err(err(&dest, "move"))?;
        let mut f = File::options().create(true).append(true).open(&log).map_err(err(&log, "open log"))?;
        f.write_all(line.as_bytes()).and_then(|()| f.sync_all()).map_err(err(&log, "write log"))?;
        Ok(Quarantined { file: file.to_path_buf(), moved_to: dest, bytes })
    }
}
