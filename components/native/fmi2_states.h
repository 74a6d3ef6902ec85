/* The FMI 2.0 co-simulation state machine (FMI 2.0, section 4.2.4): the
 * states, the calls allowed in each, and the log categories. Shared by the
 * native FMUs' glue (fmi2_glue.c) and the pythonfmu FMUs' C front
 * (fmi2_shim.c), so that both kinds refuse the same calls. */
#ifndef RDOB_FMI2_STATES_H
#define RDOB_FMI2_STATES_H

#include <string.h>

typedef enum {
    StartAndEnd = 1 << 0,
    Instantiated = 1 << 1,
    InitializationMode = 1 << 2,
    StepComplete = 1 << 3,
    StepFailed = 1 << 4,
    Terminated = 1 << 5,
    Error = 1 << 6,
    Fatal = 1 << 7          /* after fmi2Fatal only fmi2FreeInstance */
} State;

#define ANY_LIVE (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated | Error)
#define MASK_SetDebugLogging ANY_LIVE
#define MASK_SetupExperiment Instantiated
#define MASK_EnterInitializationMode Instantiated
#define MASK_ExitInitializationMode InitializationMode
#define MASK_Terminate (StepComplete | StepFailed)
#define MASK_Reset ANY_LIVE
#define MASK_Get (InitializationMode | StepComplete | StepFailed | Terminated | Error)
#define MASK_Set (Instantiated | InitializationMode | StepComplete)
#define MASK_SetFixed (Instantiated | InitializationMode)
#define MASK_FMUstate ANY_LIVE
#define MASK_DoStep StepComplete

static inline const char *state_name(int state) {
    switch (state) {
    case Instantiated: return "instantiated";
    case InitializationMode: return "initialization mode";
    case StepComplete: return "step complete (initialised)";
    case StepFailed: return "step failed";
    case Terminated: return "terminated";
    case Fatal: return "fatal (after fmi2Fatal only fmi2FreeInstance)";
    default: return "error";
    }
}

enum { LOG_WARNING, LOG_DISCARD, LOG_ERROR, LOG_FATAL, LOG_ALL, LOG_EVENTS, N_CATEGORIES };
static const char *const CATEGORIES[N_CATEGORIES] = {
    "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll",
    "logEvents"};

/* The index of a log category name, or -1 for a name this FMU does not know. */
static inline int category_index(const char *name) {
    for (int j = 0; j < N_CATEGORIES; j++)
        if (name && strcmp(name, CATEGORIES[j]) == 0) return j;
    return -1;
}

#endif
