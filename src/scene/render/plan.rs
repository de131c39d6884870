//! ASCII floor plans: one character per 0.5 m grid cell, parsed into a [`Plan`], and the
//! built-in layouts.
//!
//! Coordinates: column `c` (0 = leftmost drawn column) and row `r` (0 = first line) map to
//! `x = c * GRID_SIZE` and `z = (rows - 1 - r) * GRID_SIZE`, so +x is to the right of the map
//! and +z is up the map ("north"), the way a floor plan is read. Heading 0 faces +z, 90 faces
//! +x: turning right on the map is turning clockwise, as for a person looking at the plan.
//!
//! Anything outside the drawn rectangle, and the blank padding of short lines, is wall: a plan
//! never leaks, so users may draw only the interior or leave rows ragged.

use std::fmt;

use thiserror::Error;

/// What one grid cell holds. Free cells are where the agent can stand; everything else blocks
/// movement. Wall fixtures (window, mirror, picture, door) are walls with something drawn on
/// the faces that look into the room.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cell {
    /// Plain wall (`#`, and blank padding).
    Wall,
    /// Free floor with tiles (`.`).
    Floor,
    /// Free floor with wooden planks (`,`).
    Wood,
    /// A free doorway cell (`+`) with a frame and lintel, usually in a dividing wall.
    Doorway,
    Window,
    Mirror,
    Picture,
    Door,
    Bathtub,
    Toilet,
    Sink,
    Cabinet,
    Counter,
    Fridge,
    Stove,
    Washer,
    Sofa,
    Table,
    Chair,
    Bed,
    Shelf,
    Television,
    Plant,
    Lamp,
}

/// Every character a plan may contain, with its cell and a name for messages and docs.
pub const LEGEND: &[(char, Cell, &str)] = &[
    ('#', Cell::Wall, "wall"),
    (' ', Cell::Wall, "outside (wall)"),
    ('.', Cell::Floor, "tiled floor"),
    (',', Cell::Wood, "wooden floor"),
    ('+', Cell::Doorway, "doorway (free)"),
    ('W', Cell::Window, "window (in a wall)"),
    ('M', Cell::Mirror, "mirror (in a wall)"),
    ('A', Cell::Picture, "picture (in a wall)"),
    ('N', Cell::Door, "closed door (in a wall)"),
    ('B', Cell::Bathtub, "bathtub"),
    ('T', Cell::Toilet, "toilet"),
    ('S', Cell::Sink, "sink"),
    ('C', Cell::Cabinet, "cabinet"),
    ('K', Cell::Counter, "counter"),
    ('F', Cell::Fridge, "fridge"),
    ('V', Cell::Stove, "stove"),
    ('X', Cell::Washer, "washing machine"),
    ('O', Cell::Sofa, "sofa"),
    ('D', Cell::Table, "table"),
    ('R', Cell::Chair, "chair"),
    ('E', Cell::Bed, "bed"),
    ('H', Cell::Shelf, "bookshelf"),
    ('Y', Cell::Television, "television"),
    ('P', Cell::Plant, "plant"),
    ('L', Cell::Lamp, "floor lamp"),
];

impl Cell {
    pub fn from_char(symbol: char) -> Option<Cell> {
        LEGEND
            .iter()
            .find(|(c, _, _)| *c == symbol)
            .map(|(_, cell, _)| *cell)
    }

    /// The character that draws this cell (`#` for walls, never the blank).
    pub fn symbol(self) -> char {
        LEGEND
            .iter()
            .find(|(_, cell, _)| *cell == self)
            .map(|(c, _, _)| *c)
            .unwrap_or('#')
    }

    pub fn name(self) -> &'static str {
        LEGEND
            .iter()
            .find(|(_, cell, _)| *cell == self)
            .map(|(_, _, name)| *name)
            .unwrap_or("wall")
    }

    /// Whether the agent may stand here.
    pub fn is_free(self) -> bool {
        matches!(self, Cell::Floor | Cell::Wood | Cell::Doorway)
    }

    /// Full-height, full-cell blockers: plain walls and wall fixtures.
    pub fn is_wall(self) -> bool {
        matches!(
            self,
            Cell::Wall | Cell::Window | Cell::Mirror | Cell::Picture | Cell::Door
        )
    }

    /// Objects standing in the room (blocking, drawn as furniture).
    pub fn is_furniture(self) -> bool {
        !self.is_free() && !self.is_wall()
    }
}

/// Why a plan was rejected. Positions are 1-based, as editors show them.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum PlanError {
    #[error("the floor plan is empty")]
    Empty,

    #[error(
        "line {line}, column {column}: unknown character {character:?} in the floor plan (known: {})",
        known_symbols()
    )]
    UnknownCharacter {
        line: usize,
        column: usize,
        character: char,
    },

    #[error(
        "the floor plan has no free cell ('.', ',' or '+'), so the agent has nowhere to stand"
    )]
    NoFreeCell,

    #[error("the floor plan is {width}x{height} cells with {free} free cells; at most {max_side} cells a side and {max_free} free cells are supported")]
    TooLarge {
        width: usize,
        height: usize,
        free: usize,
        max_side: usize,
        max_free: usize,
    },
}

fn known_symbols() -> String {
    LEGEND
        .iter()
        .filter(|(c, _, _)| *c != ' ')
        .map(|(c, _, name)| format!("'{c}' {name}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Longest side of a plan, in cells. Far beyond any room; it bounds memory and ray length.
pub const MAX_SIDE: usize = 512;
/// Most free cells: four states each must stay below the scene's state limit (65535).
pub const MAX_FREE: usize = 16_000;

/// A parsed floor plan: a rectangle of cells, row 0 at the top of the drawing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    width: usize,
    height: usize,
    cells: Vec<Cell>,
}

impl Plan {
    /// Parses an ASCII plan (see [`LEGEND`]). Blank lines before and after the drawing and
    /// indentation common to all lines are dropped, so plans can sit indented in source code;
    /// ragged lines are padded with wall.
    pub fn parse(text: &str) -> Result<Plan, PlanError> {
        let lines: Vec<(usize, &str)> = text
            .split('\n')
            .map(|line| line.strip_suffix('\r').unwrap_or(line))
            .enumerate()
            .map(|(index, line)| (index + 1, line))
            .collect();
        let is_blank = |line: &str| line.chars().all(|c| c == ' ');
        let first = lines.iter().position(|(_, l)| !is_blank(l));
        let last = lines.iter().rposition(|(_, l)| !is_blank(l));
        let (first, last) = match (first, last) {
            (Some(first), Some(last)) => (first, last),
            _ => return Err(PlanError::Empty),
        };
        let body = &lines[first..=last];
        let indent = body
            .iter()
            .filter(|(_, l)| !is_blank(l))
            .map(|(_, l)| l.chars().take_while(|c| *c == ' ').count())
            .min()
            .unwrap_or(0);
        let mut rows: Vec<Vec<Cell>> = Vec::with_capacity(body.len());
        for (line, text) in body {
            let text = text.trim_end_matches(' ');
            let mut row = Vec::new();
            for (column, character) in text.chars().enumerate() {
                let cell = Cell::from_char(character).ok_or(PlanError::UnknownCharacter {
                    line: *line,
                    column: column + 1,
                    character,
                })?;
                if column >= indent {
                    row.push(cell);
                }
            }
            rows.push(row);
        }
        let height = rows.len();
        let width = rows.iter().map(Vec::len).max().unwrap_or(0);
        let free = rows.iter().flatten().filter(|c| c.is_free()).count();
        if width > MAX_SIDE || height > MAX_SIDE || free > MAX_FREE {
            return Err(PlanError::TooLarge {
                width,
                height,
                free,
                max_side: MAX_SIDE,
                max_free: MAX_FREE,
            });
        }
        if free == 0 {
            return Err(PlanError::NoFreeCell);
        }
        let mut cells = Vec::with_capacity(width * height);
        for row in rows {
            let pad = width - row.len();
            cells.extend(row);
            cells.extend(std::iter::repeat_n(Cell::Wall, pad));
        }
        Ok(Plan {
            width,
            height,
            cells,
        })
    }

    /// A built-in layout by name (see [`Plan::builtin_names`]).
    pub fn builtin(name: &str) -> Option<Plan> {
        BUILTINS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, text)| Plan::parse(text).expect("built-in plans parse"))
    }

    /// Names of the built-in layouts, the default (`bathroom`) first.
    pub fn builtin_names() -> &'static [&'static str] {
        &["bathroom", "kitchen", "flat", "tiny"]
    }

    /// Width in cells (columns).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in cells (rows).
    pub fn height(&self) -> usize {
        self.height
    }

    /// The cell at a column and row; wall outside the drawing, so callers need no bounds checks
    /// when looking at neighbours.
    pub fn cell(&self, column: i64, row: i64) -> Cell {
        if column < 0 || row < 0 || column as usize >= self.width || row as usize >= self.height {
            Cell::Wall
        } else {
            self.cells[row as usize * self.width + column as usize]
        }
    }

    /// Free cells as (column, row), in reading order: the order states are numbered in.
    pub fn free_cells(&self) -> Vec<(usize, usize)> {
        (0..self.height)
            .flat_map(|row| (0..self.width).map(move |column| (column, row)))
            .filter(|&(column, row)| self.cells[row * self.width + column].is_free())
            .collect()
    }

    pub fn free_count(&self) -> usize {
        self.cells.iter().filter(|c| c.is_free()).count()
    }

    /// Pose coordinates (x, z) in metres of a cell's centre.
    pub fn position(&self, column: usize, row: usize) -> (f32, f32) {
        (
            column as f32 * crate::scene::GRID_SIZE,
            (self.height - 1 - row) as f32 * crate::scene::GRID_SIZE,
        )
    }
}

/// Draws the plan back as text (walls as `#`), one line per row; `Plan::parse` reads it back to
/// an equal plan.
impl fmt::Display for Plan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for row in 0..self.height {
            let line: String = (0..self.width)
                .map(|column| self.cells[row * self.width + column].symbol())
                .collect();
            writeln!(f, "{line}")?;
        }
        Ok(())
    }
}

/// The built-in layouts. Free-cell counts are pinned by tests/integration/render.rs.
const BUILTINS: &[(&str, &str)] = &[
    // 45 free cells = 180 states, the size of AI2-THOR's bathroom_02 used by the paper.
    (
        "bathroom",
        "
###WW##MM##
#BBBB..SST#
#BBBB.....#
A.........#
#........XN
#.........N
#C........#
#CP...HHH.#
#####A#####
",
    ),
    // 90 free cells = 360 states: counters with a stove and sink, a table with chairs.
    (
        "kitchen",
        "
####WWW##WW###
#FKKVKKSKKKCC#
#............#
#............A
#...R.R......#
#..RDDD......#
#...DDDR.....#
#...R.R.....P#
#............#
#HH..........#
#CC.........L#
#####NN#######
",
    ),
    // 109 free cells = 436 states: a living room and a bedroom joined by a doorway.
    (
        "flat",
        "
########WW####WW####
#HHH,,YY,,,#.EE..CC#
#,,,,,,,,,P#.EE....#
A,,,,,,,,,,#.EE....#
#,,,,,,,,,,+.EE....#
#,,,,,DD,,,+.......M
#L,,,,,,,,,#.......M
#,,,,,,,,,,#P....HH#
#P,,,OOOO,L#L......#
##NN##########AA####
",
    ),
    // 10 free cells = 40 states, for quick tests.
    (
        "tiny",
        "
##WW##
#P...#
#....A
#...C#
###M##
",
    ),
];
