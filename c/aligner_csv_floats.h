/* The CSV reader's numbers parsed in one pass over a block of data lines
 * (aligner/io/csv_floats.py): the decimals every plain record holds, each correctly
 * rounded to the nearest double as Python's float() rounds it; anything else left to the
 * reader's other parsers. */
#ifndef ALIGNER_CSV_FLOATS_H
#define ALIGNER_CSV_FLOATS_H

/* Parse the n lines of text[0 .. len-1] (separated by '\n', none after the last), each of
 * exactly `width` comma-separated fields. For each field j with wanted[j] != 0, its
 * number goes to out[col * n + line], col the count of wanted fields before j (one row
 * of out per wanted column). A field is accepted in the form
 *     [spaces] [+|-] digits [. [digits]] [(e|E) [+|-] digits] [spaces]
 * or with no digits before the point and at least one after it (spaces: ' ' or '\t'),
 * an exponent of at most 5 digits (and at most 127 characters for strtod's); its value is the decimal correctly rounded to the
 * nearest double (ties to even), the sign kept (-0 is -0.0): up to 19 significant digits
 * within 27 decades by one x87 operation, others by strtod (glibc's, correctly rounded).
 * Fields not wanted are only counted.
 * Returns 0 when every line and every wanted field is so (out all written); 1 at the
 * first that is not (a different field count, a field of another form: 'nan', 'inf',
 * '1_000', an empty one, one beyond the doubles (1e400), one strtod does not read whole
 * (a locale whose decimal point is not '.'); out partly written, to be ignored); 2 when
 * this build cannot round so (long double not the x87 80-bit format). */
int aligner_csv_floats(const char *text, long len, long n, long width, const unsigned char *wanted,
                       double *out);

#endif
