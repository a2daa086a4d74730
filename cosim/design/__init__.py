"""The offline design: LMIs, the noninteracting and ITS gain sets, certification, analysis."""
