//! Positions a room can hold: a coordinate far beyond any room (`x = 3e38`,
//! a driver's uninitialised value, millimetres read as metres) is refused
//! with the row that gave it, never answered as if it were a scene.
//! Whole files are refused at the first such node; live sources (`hoi infer
//! --input -`, `hoi ros2`) skip the graph and count it.

use std::path::Path;

use super::{DataError, Graph};

/// The first node of `g` with a coordinate beyond `max` metres from the
/// origin on any axis (`data.max_position`), as an error naming its row.
pub fn check(g: &Graph, max: f32, file: &Path) -> Result<(), DataError> {
    let Some((node, axis)) = g.nodes.iter().find_map(|n| {
        n.pos
            .iter()
            .position(|v| v.abs() > max)
            .map(|axis| (n, axis))
    }) else {
        return Ok(());
    };
    let (file, line) = super::source_of(file, g, node.line, false);
    Err(DataError {
        file,
        line,
        column: 0,
        message: format!(
            "{} of {:?} (sample {:?}) is {:e} m, beyond data.max_position = {max} m: positions are metres in the robot's or the room's frame; raise data.max_position if your frame really is that large",
            ["x", "y", "z"][axis],
            node.object,
            g.sample,
            node.pos[axis]
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Node;

    #[test]
    fn a_coordinate_beyond_the_bound_names_its_axis_and_row() {
        let node = |object: &str, pos: [f32; 3], line| Node {
            object: object.into(),
            pos,
            line,
            ..Default::default()
        };
        let mut g = Graph {
            sample: "s".into(),
            frame: 0,
            robot: String::new(),
            label: None,
            nodes: vec![
                node("face", [0.0, -0.2, 1.0], 2),
                node("cup", [0.1, 1e20, 0.9], 3),
            ],
        };
        let e = check(&g, 1000.0, Path::new("d.csv")).unwrap_err();
        assert_eq!((e.line, e.column), (3, 0));
        assert!(
            e.message
                .starts_with("y of \"cup\" (sample \"s\") is 1e20 m"),
            "{}",
            e.message
        );
        // At the bound itself, and negative values within it, are rooms.
        g.nodes[1].pos = [-1000.0, 0.0, 1000.0];
        assert!(check(&g, 1000.0, Path::new("d.csv")).is_ok());
    }
}
