/* What differs between the platforms the standalone FMU is built for, in one place: Linux x86-64
 * (binaries/linux64, gcc) and Windows x86-64 (binaries/win64, cross-compiled with MinGW-w64). The rest of
 * the C sources is the same on both. The fmi2 functions are exported by fmi2Functions.h itself
 * (FMI2_Export: __declspec(dllexport) on Windows, default visibility elsewhere).
 *
 * Windows differs in three ways:
 * - the SUNDIALS DLLs beside <id>.dll are not found by the loader when a host loads <id>.dll (Windows
 *   searches the host's folder, not the DLL's; Linux has rpath $ORIGIN). The DLL imports them delay-loaded
 *   (dlltool --output-delaylib), and ca_platform_ready loads each one from the folder of <id>.dll by its
 *   full path before the first SUNDIALS call, so the delay-load helper finds it loaded;
 * - file names are UTF-16: ca_fopen opens a UTF-8 path (a decoded file: URI) through _wfopen, and
 *   ca_native_path turns the path of a file:///C:/... URI into C:/...;
 * - SUNDIALS's DLLs use Microsoft's C run time (ucrtbase), this DLL MinGW's (msvcrt): memory that SUNDIALS
 *   allocates for the caller goes back through ca_sundials_free, the free of its own heap;
 * - the C libraries' exp, pow and hypot differ in the last bit: platform_win_math.c has the GNU C
 *   library's, and ca_platform_ready points the SUNDIALS DLLs' import of pow at it, so that both binaries
 *   give the same numbers bit for bit.
 */
#ifndef CONTINUUM_ARM_PLATFORM_H
#define CONTINUUM_ARM_PLATFORM_H

#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#ifdef _WIN32

/* Load the SUNDIALS DLLs this DLL imports from its own folder and point their pow at ours
 * (platform_win.c): 1, or 0 with the reason in why[size] (a DLL not found there, or not loadable: the
 * run-time DLLs it needs). */
int ca_platform_ready(char *why, size_t size);
FILE *ca_fopen(const char *utf8_path, const char *mode);
void ca_sundials_free(void *p);

/* "/C:/dir" (the path of file:///C:/dir) -> "C:/dir", in place; other paths unchanged. */
static inline void ca_native_path(char *path)
{
    const char d = path[1];
    if (path[0] == '/' && ((d >= 'A' && d <= 'Z') || (d >= 'a' && d <= 'z')) && (path[2] == ':' || path[2] == '|')) {
        for (char *p = path; (*p = p[1]) != '\0'; p++) {}
        path[1] = ':';
    }
}

#else

static inline int ca_platform_ready(char *why, size_t size) { (void)why, (void)size; return 1; }
static inline FILE *ca_fopen(const char *path, const char *mode) { return fopen(path, mode); }
static inline void ca_sundials_free(void *p) { free(p); }
static inline void ca_native_path(char *path) { (void)path; }

#endif

#endif
