/* The FMI 2.0 state machines, co-simulation (FMI 2.0, section 4.2.4) and
 * model exchange (section 3.2.3): the states and the calls allowed in each.
 * The pythonfmu front never enters the ME states. Shared by the native FMUs'
 * glue (fmi2_glue.c) and the pythonfmu FMUs' C front (fmi2_shim.c), so that
 * both kinds refuse the same calls. */
#ifndef RDOB_FMI2_STATES_H
#define RDOB_FMI2_STATES_H

typedef enum {
    StartAndEnd = 1 << 0,
    Instantiated = 1 << 1,
    InitializationMode = 1 << 2,
    StepComplete = 1 << 3,
    StepFailed = 1 << 4,
    Terminated = 1 << 5,
    Error = 1 << 6,
    Fatal = 1 << 7,     /* after fmi2Fatal only fmi2FreeInstance */
    EventMode = 1 << 8, /* model exchange */
    ContinuousTimeMode = 1 << 9
} State;

#define ME_MODES (EventMode | ContinuousTimeMode)
#define ANY_LIVE (Instantiated | InitializationMode | StepComplete | StepFailed | Terminated | Error | ME_MODES)
#define MASK_SetDebugLogging ANY_LIVE
#define MASK_SetupExperiment Instantiated
#define MASK_EnterInitializationMode Instantiated
#define MASK_ExitInitializationMode InitializationMode
#define MASK_Terminate (StepComplete | StepFailed | ME_MODES)
#define MASK_Reset ANY_LIVE
#define MASK_Get (InitializationMode | StepComplete | StepFailed | Terminated | Error | ME_MODES)
#define MASK_Set (Instantiated | InitializationMode | StepComplete | ME_MODES)
#define MASK_SetFixed (Instantiated | InitializationMode)
#define MASK_FMUstate ANY_LIVE
#define MASK_DoStep StepComplete
/* model exchange (Reference-FMUs' fmi2Functions.c masks) */
#define MASK_EnterEventMode ME_MODES
#define MASK_NewDiscreteStates EventMode
#define MASK_EnterContinuousTimeMode EventMode
#define MASK_CompletedIntegratorStep ContinuousTimeMode
#define MASK_SetTime ME_MODES
#define MASK_SetContinuousStates ContinuousTimeMode
#define MASK_GetEventIndicators (InitializationMode | ME_MODES | Terminated | Error)
#define MASK_GetContinuousStates MASK_GetEventIndicators
#define MASK_GetDerivatives (InitializationMode | ME_MODES | Terminated | Error)
#define MASK_GetNominals (Instantiated | InitializationMode | ME_MODES | Terminated | Error)
#define MASK_GetDirectionalDerivative MASK_GetDerivatives

static inline const char *state_name(int state) {
    switch (state) {
    case Instantiated: return "instantiated";
    case InitializationMode: return "initialization mode";
    case StepComplete: return "step complete (initialised)";
    case StepFailed: return "step failed";
    case Terminated: return "terminated";
    case EventMode: return "event mode";
    case ContinuousTimeMode: return "continuous-time mode";
    case Fatal: return "fatal (after fmi2Fatal only fmi2FreeInstance)";
    default: return "error";
    }
}

#endif
