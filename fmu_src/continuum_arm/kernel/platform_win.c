/* The Windows part of platform.h, compiled into binaries/win64/<id>.dll only. No mutable global state:
 * what it needs (this DLL's folder, the loaded modules) it asks Windows for at each call. */
#include "platform.h"

#include <math.h>
#include <string.h>
#include <wchar.h>
#include <windows.h>

#define PATH_CHARS 4096   /* UTF-16 units of the longest path handled */

/* The DLLs this DLL imports delay-loaded, as the builder links them (continuum_arm/fmu/platforms.py):
 * -DCA_DELAY_LOADED='"a.dll", "b.dll"' (GNU ld does not fill the image's delay-import directory). */
#ifndef CA_DELAY_LOADED
#error "compile with -DCA_DELAY_LOADED=<the delay-loaded DLLs' names, quoted, comma-separated>"
#endif
static const char *const DELAY_LOADED[] = {CA_DELAY_LOADED};

/* The folder of this DLL with a trailing separator, in dir[PATH_CHARS]; its length, 0 on failure. */
static size_t own_folder(wchar_t *dir)
{
    HMODULE self = NULL;
    if (!GetModuleHandleExW(GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS | GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
                            (LPCWSTR)(void *)own_folder, &self))
        return 0;
    const DWORD n = GetModuleFileNameW(self, dir, PATH_CHARS);
    if (n == 0 || n >= PATH_CHARS) return 0;
    size_t end = n;
    while (end > 0 && dir[end - 1] != L'\\' && dir[end - 1] != L'/') end--;
    dir[end] = L'\0';
    return end;
}

/* Point the import of the C run-time function `name` (from an api-ms-win-crt-math-* set) of the loaded
 * DLL `module` at `target`. The import table's page is left writable, so that instances made on several
 * threads at once only ever write the same address there. 1, or 0 when the page cannot be made writable. */
static int redirect_math_import(HMODULE module, const char *name, void *target)
{
    unsigned char *base = (unsigned char *)module;
    const IMAGE_NT_HEADERS *nt = (const IMAGE_NT_HEADERS *)(base + ((const IMAGE_DOS_HEADER *)base)->e_lfanew);
    const IMAGE_DATA_DIRECTORY *dir = &nt->OptionalHeader.DataDirectory[IMAGE_DIRECTORY_ENTRY_IMPORT];
    if (dir->VirtualAddress == 0) return 1;
    for (const IMAGE_IMPORT_DESCRIPTOR *d = (const void *)(base + dir->VirtualAddress); d->Name; d++) {
        if (_strnicmp((const char *)(base + d->Name), "api-ms-win-crt-math-", 20) != 0) continue;
        const IMAGE_THUNK_DATA *names = (const void *)(base + (d->OriginalFirstThunk ? d->OriginalFirstThunk : d->FirstThunk));
        IMAGE_THUNK_DATA *slot = (void *)(base + d->FirstThunk);
        for (; names->u1.AddressOfData; names++, slot++) {
            if (IMAGE_SNAP_BY_ORDINAL(names->u1.Ordinal)) continue;
            const IMAGE_IMPORT_BY_NAME *by_name = (const void *)(base + names->u1.AddressOfData);
            if (strcmp((const char *)by_name->Name, name) != 0 || slot->u1.Function == (ULONG_PTR)target) continue;
            DWORD old;
            if (!VirtualProtect(&slot->u1.Function, sizeof slot->u1.Function, PAGE_READWRITE, &old)) return 0;
            slot->u1.Function = (ULONG_PTR)target;
        }
    }
    return 1;
}

int ca_platform_ready(char *why, size_t size)
{
    wchar_t path[PATH_CHARS];
    const size_t folder = own_folder(path);
    if (folder == 0) {
        snprintf(why, size, "the folder of this FMU's DLL is unknown (GetModuleFileNameW: error %lu)",
                 (unsigned long)GetLastError());
        return 0;
    }
    for (size_t k = 0; k < sizeof DELAY_LOADED / sizeof DELAY_LOADED[0]; k++) {
        const char *name = DELAY_LOADED[k];
        wchar_t *file = path + folder;
        if (MultiByteToWideChar(CP_ACP, 0, name, -1, file, (int)(PATH_CHARS - folder)) == 0) {
            snprintf(why, size, "the library name %s is too long for the path of this FMU's DLL", name);
            return 0;
        }
        HMODULE module = GetModuleHandleW(file);   /* loaded already (the names carry a hash of their build) */
        if (!module) module = LoadLibraryExW(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
        if (module) {
            /* CVODE's step-size control calls pow: the one of platform_win_math.c, as on Linux */
            if (redirect_math_import(module, "pow", (void *)pow)) continue;
            snprintf(why, size, "the import of pow of %s cannot be redirected (VirtualProtect: error %lu)", name,
                     (unsigned long)GetLastError());
            return 0;
        }
        const unsigned long error = GetLastError();
        if (GetFileAttributesW(path) == INVALID_FILE_ATTRIBUTES)
            snprintf(why, size, "the SUNDIALS library %s is missing from the folder of this FMU's DLL "
                     "(binaries/win64: unpack the whole FMU)", name);
        else
            snprintf(why, size, "the SUNDIALS library %s beside this FMU's DLL does not load (error %lu): a DLL "
                     "it needs is missing, likely VCRUNTIME140.dll (install the Microsoft Visual C++ "
                     "Redistributable for Visual Studio 2015-2022, x64) or the Universal C Runtime "
                     "(part of Windows 10 and later)", name, error);
        return 0;
    }
    return 1;
}

FILE *ca_fopen(const char *utf8_path, const char *mode)
{
    wchar_t wpath[PATH_CHARS], wmode[16];
    if (MultiByteToWideChar(CP_UTF8, MB_ERR_INVALID_CHARS, utf8_path, -1, wpath, PATH_CHARS) == 0 ||
        MultiByteToWideChar(CP_UTF8, 0, mode, -1, wmode, 16) == 0)
        return fopen(utf8_path, mode);   /* not UTF-8: the bytes as the ANSI code page has them */
    return _wfopen(wpath, wmode);
}

void ca_sundials_free(void *p)
{
    if (!p) return;
    HMODULE ucrt = GetModuleHandleW(L"ucrtbase.dll");
    void (*ucrt_free)(void *) = ucrt ? (void (*)(void *))(void *)GetProcAddress(ucrt, "free") : NULL;
    if (ucrt_free) ucrt_free(p);   /* else leave it: freeing it on another heap would corrupt that heap */
}
