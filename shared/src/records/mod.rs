//! The records the rig writes: every file schema in one place, and the folders they go in.
//!
//! - [`table`]: a CSV file of typed rows, written and read with the `csv` crate (quoting,
//!   header and field checks, errors naming file and line);
//! - [`schema`]: every table of a record folder (`bodies.csv`, `systems.csv`,
//!   `thrust.csv`, `nozzles.csv`, `events.csv`, `shapes.csv`, and a run's own), one row
//!   type each, the same for a plan and a run;
//! - [`plan`]: the record of a plan, streamed;
//! - [`summary`]: `summary.toml` of a run, through serde;
//! - [`folder`]: output folders that never replace what is not ours.

pub mod folder;
pub mod plan;
pub mod schema;
pub mod summary;
pub mod table;

pub use schema::*;
pub use table::{Table, TableError, TableWriter};

/// The rows of a bodies-format table grouped by time: for each output time, its rows in
/// file order. Reads the whole file (for the tools; the checks of long runs should use
/// [`Table::for_each`]).
pub fn read_groups(
    table: &Table<BodyRow>,
    dir: &std::path::Path,
) -> Result<Vec<Vec<BodyRow>>, TableError> {
    let mut groups: Vec<Vec<BodyRow>> = Vec::new();
    table.for_each(dir, |r, _| {
        match groups.last_mut() {
            Some(g) if g[0].t == r.t => g.push(r),
            _ => groups.push(vec![r]),
        }
        Ok(())
    })?;
    Ok(groups)
}

/// The rows of the last output time of a bodies-format table (streamed: any length).
pub fn last_group(
    table: &Table<BodyRow>,
    dir: &std::path::Path,
) -> Result<Vec<BodyRow>, TableError> {
    let mut last: Vec<BodyRow> = Vec::new();
    table.for_each(dir, |r, _| {
        if last.first().is_some_and(|f| f.t != r.t) {
            last.clear();
        }
        last.push(r);
        Ok(())
    })?;
    Ok(last)
}
