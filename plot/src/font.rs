//! A hand-drawn 5x7 bitmap font for printable ASCII (32..=126), with two
//! extra descender rows so `g`, `j`, `p`, `q`, `y` and `,` hang below the
//! baseline instead of being squashed into the cap height.
//!
//! Glyphs are written as pictures (`#` = ink, `.` = paper, rows separated by
//! spaces) and packed into bit rows at compile time, so the table stays
//! reviewable by eye and costs nothing at run time.

/// Glyph cell width in font pixels (ink columns).
pub const GLYPH_WIDTH: u32 = 5;
/// Rows from the top of a capital to the baseline.
pub const CAP_HEIGHT: u32 = 7;
/// Total glyph rows including the descender rows.
pub const GLYPH_ROWS: u32 = 9;
/// Horizontal advance per character in font pixels (one column of spacing).
pub const ADVANCE: u32 = GLYPH_WIDTH + 1;
/// Vertical advance per text line in font pixels.
pub const LINE_HEIGHT: u32 = GLYPH_ROWS + 1;

const FIRST: u8 = b' ';
const LAST: u8 = b'~';

/// Packed rows of one glyph; bit 4 is the leftmost column.
pub type GlyphRows = [u8; GLYPH_ROWS as usize];

/// Shown for characters outside the table so missing glyphs are visible
/// rather than silently dropped.
const REPLACEMENT: GlyphRows = parse(
    "##### #...# #...# #...# #...# #...# #####",
);

const fn parse(picture: &str) -> GlyphRows {
    let bytes = picture.as_bytes();
    let mut rows = [0u8; GLYPH_ROWS as usize];
    let mut row = 0;
    let mut col = 0;
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b' ' => {
                row += 1;
                col = 0;
            }
            b'#' => {
                rows[row] |= 1 << (GLYPH_WIDTH as usize - 1 - col);
                col += 1;
            }
            b'.' => col += 1,
            _ => panic!("glyph pictures use only '#', '.' and ' '"),
        }
        assert!(col <= GLYPH_WIDTH as usize, "glyph row wider than 5 columns");
        assert!(row < GLYPH_ROWS as usize, "glyph has more than 9 rows");
        i += 1;
    }
    rows
}

const PICTURES: [&str; (LAST - FIRST + 1) as usize] = [
    // ' '
    "",
    // '!'
    "..#.. ..#.. ..#.. ..#.. ..#.. ..... ..#..",
    // '"'
    ".#.#. .#.#. .#.#.",
    // '#'
    ".#.#. .#.#. ##### .#.#. ##### .#.#. .#.#.",
    // '$'
    "..#.. .#### #.#.. .###. ..#.# ####. ..#..",
    // '%'
    "##... ##..# ...#. ..#.. .#... #..## ...##",
    // '&'
    ".##.. #..#. #.#.. .#... #.#.# #..#. .##.#",
    // '\''
    "..#.. ..#.. .#...",
    // '('
    "...#. ..#.. .#... .#... .#... ..#.. ...#.",
    // ')'
    ".#... ..#.. ...#. ...#. ...#. ..#.. .#...",
    // '*'
    "..... ..#.. #.#.# .###. #.#.# ..#.. .....",
    // '+'
    "..... ..#.. ..#.. ##### ..#.. ..#.. .....",
    // ','
    "..... ..... ..... ..... ..... .##.. ..#.. .#...",
    // '-'
    "..... ..... ..... ##### ..... ..... .....",
    // '.'
    "..... ..... ..... ..... ..... .##.. .##..",
    // '/'
    "..... ....# ...#. ..#.. .#... #.... .....",
    // '0'
    ".###. #...# #..## #.#.# ##..# #...# .###.",
    // '1'
    "..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###.",
    // '2'
    ".###. #...# ....# ...#. ..#.. .#... #####",
    // '3'
    "##### ...#. ..#.. ...#. ....# #...# .###.",
    // '4'
    "...#. ..##. .#.#. #..#. ##### ...#. ...#.",
    // '5'
    "##### #.... ####. ....# ....# #...# .###.",
    // '6'
    "..##. .#... #.... ####. #...# #...# .###.",
    // '7'
    "##### ....# ...#. ..#.. .#... .#... .#...",
    // '8'
    ".###. #...# #...# .###. #...# #...# .###.",
    // '9'
    ".###. #...# #...# .#### ....# ...#. .##..",
    // ':'
    "..... .##.. .##.. ..... .##.. .##.. .....",
    // ';'
    "..... .##.. .##.. ..... .##.. ..#.. .#...",
    // '<'
    "...#. ..#.. .#... #.... .#... ..#.. ...#.",
    // '='
    "..... ..... ##### ..... ##### ..... .....",
    // '>'
    ".#... ..#.. ...#. ....# ...#. ..#.. .#...",
    // '?'
    ".###. #...# ....# ...#. ..#.. ..... ..#..",
    // '@'
    ".###. #...# ....# .##.# #.#.# #.#.# .###.",
    // 'A'
    ".###. #...# #...# ##### #...# #...# #...#",
    // 'B'
    "####. #...# #...# ####. #...# #...# ####.",
    // 'C'
    ".###. #...# #.... #.... #.... #...# .###.",
    // 'D'
    "###.. #..#. #...# #...# #...# #..#. ###..",
    // 'E'
    "##### #.... #.... ####. #.... #.... #####",
    // 'F'
    "##### #.... #.... ####. #.... #.... #....",
    // 'G'
    ".###. #...# #.... #.### #...# #...# .####",
    // 'H'
    "#...# #...# #...# ##### #...# #...# #...#",
    // 'I'
    ".###. ..#.. ..#.. ..#.. ..#.. ..#.. .###.",
    // 'J'
    "..### ...#. ...#. ...#. ...#. #..#. .##..",
    // 'K'
    "#...# #..#. #.#.. ##... #.#.. #..#. #...#",
    // 'L'
    "#.... #.... #.... #.... #.... #.... #####",
    // 'M'
    "#...# ##.## #.#.# #.#.# #...# #...# #...#",
    // 'N'
    "#...# #...# ##..# #.#.# #..## #...# #...#",
    // 'O'
    ".###. #...# #...# #...# #...# #...# .###.",
    // 'P'
    "####. #...# #...# ####. #.... #.... #....",
    // 'Q'
    ".###. #...# #...# #...# #.#.# #..#. .##.#",
    // 'R'
    "####. #...# #...# ####. #.#.. #..#. #...#",
    // 'S'
    ".#### #.... #.... .###. ....# ....# ####.",
    // 'T'
    "##### ..#.. ..#.. ..#.. ..#.. ..#.. ..#..",
    // 'U'
    "#...# #...# #...# #...# #...# #...# .###.",
    // 'V'
    "#...# #...# #...# #...# #...# .#.#. ..#..",
    // 'W'
    "#...# #...# #...# #.#.# #.#.# #.#.# .#.#.",
    // 'X'
    "#...# #...# .#.#. ..#.. .#.#. #...# #...#",
    // 'Y'
    "#...# #...# .#.#. ..#.. ..#.. ..#.. ..#..",
    // 'Z'
    "##### ....# ...#. ..#.. .#... #.... #####",
    // '['
    ".###. .#... .#... .#... .#... .#... .###.",
    // '\\'
    "..... #.... .#... ..#.. ...#. ....# .....",
    // ']'
    ".###. ...#. ...#. ...#. ...#. ...#. .###.",
    // '^'
    "..#.. .#.#. #...#",
    // '_'
    "..... ..... ..... ..... ..... ..... #####",
    // '`'
    ".#... ..#.. ...#.",
    // 'a'
    "..... ..... .###. ....# .#### #...# .####",
    // 'b'
    "#.... #.... #.##. ##..# #...# #...# ####.",
    // 'c'
    "..... ..... .###. #.... #.... #...# .###.",
    // 'd'
    "....# ....# .##.# #..## #...# #...# .####",
    // 'e'
    "..... ..... .###. #...# ##### #.... .###.",
    // 'f'
    "..##. .#..# .#... ###.. .#... .#... .#...",
    // 'g'
    "..... ..... .#### #...# #...# #..## .##.# ....# .###.",
    // 'h'
    "#.... #.... #.##. ##..# #...# #...# #...#",
    // 'i'
    "..#.. ..... .##.. ..#.. ..#.. ..#.. .###.",
    // 'j'
    "...#. ..... ..##. ...#. ...#. ...#. ...#. #..#. .##..",
    // 'k'
    "#.... #.... #..#. #.#.. ##... #.#.. #..#.",
    // 'l'
    ".##.. ..#.. ..#.. ..#.. ..#.. ..#.. .###.",
    // 'm'
    "..... ..... ##.#. #.#.# #.#.# #.#.# #.#.#",
    // 'n'
    "..... ..... #.##. ##..# #...# #...# #...#",
    // 'o'
    "..... ..... .###. #...# #...# #...# .###.",
    // 'p'
    "..... ..... ####. #...# #...# #...# ####. #.... #....",
    // 'q'
    "..... ..... .#### #...# #...# #...# .#### ....# ....#",
    // 'r'
    "..... ..... #.##. ##..# #.... #.... #....",
    // 's'
    "..... ..... .#### #.... .###. ....# ####.",
    // 't'
    ".#... .#... ###.. .#... .#... .#..# ..##.",
    // 'u'
    "..... ..... #...# #...# #...# #..## .##.#",
    // 'v'
    "..... ..... #...# #...# #...# .#.#. ..#..",
    // 'w'
    "..... ..... #...# #...# #.#.# #.#.# .#.#.",
    // 'x'
    "..... ..... #...# .#.#. ..#.. .#.#. #...#",
    // 'y'
    "..... ..... #...# #...# #...# #...# .#### ....# .###.",
    // 'z'
    "..... ..... ##### ...#. ..#.. .#... #####",
    // '{'
    "...## ..#.. ..#.. .#... ..#.. ..#.. ...##",
    // '|'
    "..#.. ..#.. ..#.. ..#.. ..#.. ..#.. ..#..",
    // '}'
    "##... ..#.. ..#.. ...#. ..#.. ..#.. ##...",
    // '~'
    "..... ..... .#... #.#.# ...#. ..... .....",
];

const fn build_table() -> [GlyphRows; PICTURES.len()] {
    let mut table = [[0u8; GLYPH_ROWS as usize]; PICTURES.len()];
    let mut i = 0;
    while i < PICTURES.len() {
        table[i] = parse(PICTURES[i]);
        i += 1;
    }
    table
}

static TABLE: [GlyphRows; PICTURES.len()] = build_table();

/// The packed rows for `c`; characters outside printable ASCII get a hollow
/// box so a missing glyph shows up in the picture.
pub fn glyph(c: char) -> &'static GlyphRows {
    let code = c as u32;
    if (FIRST as u32..=LAST as u32).contains(&code) {
        &TABLE[(code - FIRST as u32) as usize]
    } else {
        &REPLACEMENT
    }
}

/// Whether the font pixel at (`col`, `row`) of `c` is inked.
pub fn is_inked(c: char, col: u32, row: u32) -> bool {
    if col >= GLYPH_WIDTH || row >= GLYPH_ROWS {
        return false;
    }
    glyph(c)[row as usize] & (1 << (GLYPH_WIDTH - 1 - col)) != 0
}

/// Size in canvas pixels of a single line of `text` drawn at `scale`:
/// (width, height). Height covers descenders so stacked lines never touch.
pub fn text_size(text: &str, scale: u32) -> (u32, u32) {
    let chars = text.chars().count() as u32;
    let width = if chars == 0 { 0 } else { chars * ADVANCE - 1 };
    (width * scale, GLYPH_ROWS * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_printable_glyph_except_space_has_ink() {
        for code in (FIRST + 1)..=LAST {
            let rows = glyph(code as char);
            assert!(rows.iter().any(|&r| r != 0), "glyph {:?} is blank", code as char);
        }
        assert!(glyph(' ').iter().all(|&r| r == 0));
    }

    #[test]
    fn glyphs_are_distinct() {
        for a in FIRST..=LAST {
            for b in (a + 1)..=LAST {
                assert_ne!(glyph(a as char), glyph(b as char), "{:?} and {:?} look the same", a as char, b as char);
            }
        }
    }

    #[test]
    fn descenders_only_on_descending_glyphs() {
        for code in FIRST..=LAST {
            let c = code as char;
            let descends = glyph(c)[CAP_HEIGHT as usize..].iter().any(|&r| r != 0);
            assert_eq!(descends, ",gjpqy".contains(c), "descender mismatch for {c:?}");
        }
    }

    #[test]
    fn picture_bits_map_left_to_right() {
        // 'L' has its stem in the leftmost column and a full bottom bar.
        assert!(is_inked('L', 0, 0));
        assert!(!is_inked('L', 4, 0));
        assert!((0..5).all(|col| is_inked('L', col, 6)));
        assert!(is_inked('\u{2603}', 0, 0), "unknown chars render the replacement box");
    }

    #[test]
    fn text_size_counts_advance_without_trailing_gap() {
        assert_eq!(text_size("", 1), (0, GLYPH_ROWS));
        assert_eq!(text_size("ab", 2), ((2 * ADVANCE - 1) * 2, GLYPH_ROWS * 2));
    }
}
