//! Small PNG drawing and plotting: top-down scenes, curves, bar charts
