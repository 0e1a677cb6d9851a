# Builds manifest.json once every index of lodestar-generate has succeeded:
#   kubectl wait --for=condition=complete job/lodestar-generate --timeout=24h && kubectl apply -f pipeline/k8s/manifest-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: lodestar-manifest
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: manifest
          image: lodestar:latest   # Dockerfile at the repo root; push to your registry
          args: ["shards", "index", "/data/dataset"]
          envFrom:
            # AWS_* (or GOOGLE_*, AZURE_*) for an object-store destination; optional.
            - secretRef: { name: lodestar-s3, optional: true }
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: lodestar-datasets }
