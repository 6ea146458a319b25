/* Makes the compiled library an importable extension module (setuptools builds it as one); its
 * functions are called through ctypes (continuum_arm/kernel/binding.py), so the module itself is empty. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

static struct PyModuleDef native_module = {PyModuleDef_HEAD_INIT, "_native", NULL, -1, NULL};

PyMODINIT_FUNC PyInit__native(void) { return PyModule_Create(&native_module); }
