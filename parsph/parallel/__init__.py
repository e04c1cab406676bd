"""All MPI communication lives in this package."""
import os


def world_size():
    """Size of MPI_COMM_WORLD, without importing mpi4py when no MPI launcher is involved."""
    launched = any(k in os.environ for k in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "SLURM_NTASKS"))
    if not launched:
        return 1
    from mpi4py import MPI
    return MPI.COMM_WORLD.Get_size()
