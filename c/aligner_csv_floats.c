/* The CSV reader's numbers in one pass (aligner_csv_floats.h).
 *
 * Rounding: a decimal w x 10^q with w < 2^64 (19 digits) and |q| <= 27 is one x87
 * extended operation away from its value: w and 10^|q| (5^27 < 2^63) are exact in the
 * 64-bit significand, so w x 10^q or w / 10^-q is the exact value rounded once to 64 bits
 * (L). Rounding L to 53 bits gives the exact value's nearest double unless a midpoint of
 * two doubles lies between the exact value and L; a midpoint has 54 significant bits, so it
 * is itself a 64-bit value, and the nearest 64-bit value to the exact one (L) could then
 * only be that midpoint: L exactly a midpoint (its 11 bits below the double's last
 * one 10000000000). Those fields (about 2 in 10,000 of a written record's), and those
 * with more digits or a decade beyond 27 (rounding residues, 1e-16 and below), are given
 * to the C library's strtod, correctly rounded in glibc (and taken only when it reads the whole
 * field: a locale whose decimal point is not '.' makes it stop short, and the field is
 * refused); every other one is correctly rounded here, the sign applied after (rounding
 * is symmetric). */
#include "aligner_csv_floats.h"

#include <float.h>
#include <stdlib.h>
#include <string.h>

#if LDBL_MANT_DIG == 64 && (defined(__x86_64__) || defined(__i386__))
#define CSV_FLOATS_X87 1
#else
#define CSV_FLOATS_X87 0
#endif

#define MAX_DIGITS 19
#define MAX_POW10 27

/* 10^q as long double, q = 0..MAX_POW10 (exact) */
static long double pow10_exact(long q)
{
    static const long double table[MAX_POW10 + 1] = {
        1e0L, 1e1L, 1e2L, 1e3L, 1e4L, 1e5L, 1e6L, 1e7L, 1e8L, 1e9L, 1e10L, 1e11L, 1e12L, 1e13L,
        1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L, 1e20L, 1e21L, 1e22L, 1e23L, 1e24L, 1e25L, 1e26L, 1e27L};
    return table[q];
}

#if CSV_FLOATS_X87
/* the low 64 bits of the x87 value's bytes: its significand */
static unsigned long long significand(long double v)
{
    unsigned long long m;
    memcpy(&m, &v, sizeof m);
    return m;
}
#endif

/* the field p[0 .. end-1] (of the accepted form, no spaces around) by strtod: 0 and
 * *value when it reads the whole field, else 1 */
static int by_strtod(const char *p, const char *end, double *value)
{
    char buf[128], *stop;
    const size_t len = (size_t)(end - p);
    double v;
    if (len >= sizeof buf)
        return 1;
    memcpy(buf, p, len);
    buf[len] = '\0';
    v = strtod(buf, &stop);
    if (stop != buf + len || !(v - v == 0.0))
        return 1;
    *value = v;
    return 0;
}

#if CSV_FLOATS_X87
/* the 8 bytes at p all ASCII digits (x86: little-endian loads) */
static int eight_digits(const char *p, unsigned long long *v)
{
    unsigned long long b;
    memcpy(&b, p, sizeof b);
    *v = b;
    return ((b & 0xF0F0F0F0F0F0F0F0ULL) | (((b + 0x0606060606060606ULL) & 0xF0F0F0F0F0F0F0F0ULL) >> 4))
           == 0x3333333333333333ULL;
}

/* the number the 8 digits b (eight_digits) spell, first byte most significant */
static unsigned long long eight_value(unsigned long long b)
{
    const unsigned long long mask = 0x000000FF000000FFULL, mul1 = 100 + (1000000ULL << 32),
                             mul2 = 1 + (10000ULL << 32);
    b -= 0x3030303030303030ULL;
    b = (b * 10) + (b >> 8);
    return (((b & mask) * mul1) + (((b >> 16) & mask) * mul2)) >> 32;
}
#endif

static int is_digit(char c)
{
    return c >= '0' && c <= '9';
}

/* the field at p (the text ends at stop): *value and the first byte after it and the
 * spaces after it (its separator, or stop), or NULL when it is not of the accepted form */
static const char *parse_field(const char *p, const char *stop, double *value)
{
#if CSV_FLOATS_X87
    unsigned long long w = 0, b;
    long digits = 0, frac = 0, exp10 = 0, q;
    int any = 0, negative = 0;
    long double x;
    const char *first, *last;
    while (p < stop && (*p == ' ' || *p == '\t'))
        p++;
    first = p;
    if (p < stop && (*p == '+' || *p == '-')) {
        negative = *p == '-';
        p++;
    }
    /* leading zeros: no significant digit */
    for (; p < stop && *p == '0'; p++)
        any = 1;
    for (; p < stop && is_digit(*p); p++) {
        any = 1;
        digits++;
        w = 10 * w + (unsigned long long)(*p - '0');
    }
    if (p < stop && *p == '.') {
        p++;
        if (digits == 0)
            for (; p < stop && *p == '0'; p++) {
                any = 1;
                frac++;
            }
        while (stop - p >= 8 && eight_digits(p, &b)) {
            w = w * 100000000ULL + eight_value(b);
            digits += 8;
            frac += 8;
            any = 1;
            p += 8;
        }
        for (; p < stop && is_digit(*p); p++) {
            any = 1;
            digits++;
            frac++;
            w = 10 * w + (unsigned long long)(*p - '0');
        }
    }
    if (!any)
        return NULL;
    if (p < stop && (*p == 'e' || *p == 'E')) {
        int eneg = 0, edigits = 0;
        p++;
        if (p < stop && (*p == '+' || *p == '-')) {
            eneg = *p == '-';
            p++;
        }
        for (; p < stop && is_digit(*p); p++) {
            if (++edigits > 5)
                return NULL;
            exp10 = 10 * exp10 + (long)(*p - '0');
        }
        if (!edigits)
            return NULL;
        if (eneg)
            exp10 = -exp10;
    }
    last = p;
    while (p < stop && (*p == ' ' || *p == '\t'))
        p++;
    q = exp10 - frac;
    if (digits > MAX_DIGITS || (digits > 0 && (q < -MAX_POW10 || q > MAX_POW10)))
        return by_strtod(first, last, value) == 0 ? p : NULL;   /* more digits, a far decade: strtod's */
    if (w == 0) {
        *value = negative ? -0.0 : 0.0;
        return p;
    }
    x = (long double)w;
    x = q >= 0 ? x * pow10_exact(q) : x / pow10_exact(-q);
    if ((significand(x) & 0x7FFULL) == 0x400ULL)       /* a midpoint: rounded twice it could be wrong */
        return by_strtod(first, last, value) == 0 ? p : NULL;
    *value = negative ? -(double)x : (double)x;
    return p;
#else
    (void)p;
    (void)stop;
    (void)value;
    return NULL;
#endif
}

int aligner_csv_floats(const char *text, long len, long n, long width, const unsigned char *wanted,
                       double *out)
{
    const char *p = text, *stop = text + len;
    long line, j;
    if (!CSV_FLOATS_X87)
        return 2;
    if (n < 1 || width < 1 || len < 0)
        return 1;
    for (line = 0; line < n; line++) {
        long col = 0;
        for (j = 0; j < width; j++) {
            const char sep = j + 1 < width ? ',' : '\n';
            if (wanted[j]) {
                p = parse_field(p, stop, out + col * n + line);
                if (p == NULL)
                    return 1;
                col++;
            } else {
                while (p < stop && *p != ',' && *p != '\n')
                    p++;
            }
            /* the field ends at its separator, the last line's last at the text's end */
            if (p < stop ? *p != sep : (j + 1 < width || line + 1 < n))
                return 1;
            if (p < stop)
                p++;
        }
    }
    return p == stop ? 0 : 1;
}
