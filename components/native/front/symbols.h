/* The internal names of external linkage with the model's prefix: each FMU's own symbols.h is generated
 * by components/packaging/native_build.py from its object files. This one, empty, serves the sources
 * compiled outside an FMU (the pythonfmu FMUs' front, components/fmi/fmi2_shim.c). */
#ifndef RDOB_SYMBOLS_H
#define RDOB_SYMBOLS_H
#endif
