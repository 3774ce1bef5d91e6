"""From a raw record to what every method consumes: common epochs, drop-outs bridged and gaps split, long CSV records in windows, gap-free segments combined, plausibility checks, time offset."""
