//! Map conversions between the shared-memory form and the grid crate's exports.
// Switched to ogm's OccupancyArray and map_saver writer once that crate's export lands.

use radarmap::share::ReceivedMap;

/// A map ready to export.
pub struct Grid<'a> {
    pub map: &'a ReceivedMap,
}

pub fn from_shared(map: &ReceivedMap) -> Grid<'_> {
    Grid { map }
}

pub fn write_all(_out: &std::path::Path, _grid: &Grid<'_>) -> Result<(), std::io::Error> {
    Err(std::io::Error::other("map export is not wired yet"))
}
